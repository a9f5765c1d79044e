"""The one-call robust viability filter on real plants, and every bad input it must refuse."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput
from robust_dexterity.models import make_parser, robots
from robust_dexterity.systems.robot_filter import add_robust_viability_filter


def _robot_plant(name, time_step=0.0):
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step)
    handles = robots.add_robot(plant, name, enforce_position_limits=True)
    plant.SetDefaultPositions(robots.home_configuration(name))
    return builder, plant, handles


@pytest.mark.parametrize("name", robots.ROBOT_NAMES)
def test_one_call_on_each_robot_reads_the_plant_limits_and_runs(name):
    builder, plant, h = _robot_plant(name)
    a_max = robots.acceleration_limits(name)
    handles = add_robust_viability_filter(
        builder,
        plant,
        h.model_instance,
        dt=0.01,
        w_max=0.0,
        acceleration_limits=a_max if a_max is not None else 5.0,
        actuation="computed_torque",
    )
    limits = handles.joints.limits
    lo = np.array([h.position_limits[n][0] for n in handles.joints.names])
    np.testing.assert_array_equal(limits.q_min, lo)  # read from the plant's joints
    assert handles.joints.names == tuple(j.name() for j in h.joints)
    # Desired: full acceleration toward the upper limits; the filter must stop every joint.
    source = builder.AddSystem(ConstantVectorSource(limits.a_max))
    builder.Connect(source.get_output_port(), handles.desired_acceleration)
    command = LogVectorOutput(handles.acceleration, builder, 0.01)
    bounds = LogVectorOutput(handles.bounds, builder, 0.01)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.2)
    ctx = simulator.get_context()
    a = command.FindLog(ctx).data()[:, 1:]
    b = bounds.FindLog(ctx).data()[:, 1:]
    n = limits.n_joints
    assert a.shape[1] >= 19
    assert np.all(b[:n] <= a + 1e-12) and np.all(a <= b[n:] + 1e-12)
    assert np.all(np.abs(a) <= limits.a_max[:, None] + 1e-12)


def test_cartesian_task_and_unknown_frame():
    builder, plant, h = _robot_plant("ur5")
    with pytest.raises(ValueError, match=r"unknown frame 'nope'.*tool0"):
        add_robust_viability_filter(
            builder,
            plant,
            h.model_instance,
            dt=0.01,
            acceleration_limits=5.0,
            task="cartesian",
            frame="nope",
        )
    handles = add_robust_viability_filter(
        builder,
        plant,
        h.model_instance,
        dt=0.01,
        acceleration_limits=5.0,
        task="cartesian",
        frame="tool0",
    )
    assert handles.ee_pose_desired is not None and handles.desired_acceleration is None


def test_w_max_beyond_the_condition_names_the_joint_and_the_largest_admissible():
    builder, plant, h = _robot_plant("panda")
    a = robots.acceleration_limits("panda")
    with pytest.raises(ValueError) as err:
        add_robust_viability_filter(
            builder, plant, h.model_instance, dt=0.01, w_max=3.0, acceleration_limits=a
        )
    message = str(err.value)
    # 3 > 7.5 / 3 on joint 2 (the first one to break it)
    assert "'panda_joint2'" in message and "largest admissible w_max" in message
    assert "2.5 rad/s^2" in message
    # The value the message gives is accepted.
    add_robust_viability_filter(
        builder, plant, h.model_instance, dt=0.01, w_max=a / 3.0, acceleration_limits=a
    )


def test_lower_not_below_upper_is_an_error_naming_the_joint():
    builder, plant, h = _robot_plant("panda")
    with pytest.raises(ValueError, match=r"'panda_joint3'.*lower position limit 1\.0 must be <"):
        add_robust_viability_filter(
            builder,
            plant,
            h.model_instance,
            dt=0.01,
            acceleration_limits=5.0,
            position_limits={"panda_joint3": (1.0, 1.0)},
        )


def test_dt_too_long_for_the_velocity_condition():
    builder, plant, h = _robot_plant("kinova")
    with pytest.raises(ValueError, match=r"'j2s6s200_joint_1'.*even w_max = 0.*shorter dt"):
        add_robust_viability_filter(
            builder, plant, h.model_instance, dt=0.5, acceleration_limits=5.0
        )


def test_missing_and_malformed_acceleration_limits():
    builder, plant, h = _robot_plant("ur5")
    with pytest.raises(ValueError, match="acceleration_limits is required"):
        add_robust_viability_filter(builder, plant, h.model_instance, dt=0.01)
    with pytest.raises(ValueError, match="has 2 values but there are 6 joints"):
        add_robust_viability_filter(
            builder, plant, h.model_instance, dt=0.01, acceleration_limits=[1.0, 2.0]
        )
    with pytest.raises(ValueError, match=r"'elbow_joint': acceleration limit -1\.0"):
        add_robust_viability_filter(
            builder,
            plant,
            h.model_instance,
            dt=0.01,
            acceleration_limits={
                n: (-1.0 if n == "elbow_joint" else 1.0) for n in robots.robot_spec("ur5").joints
            },
        )


_LINK = """<link name="{name}"><inertial><mass value="1"/>
  <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>"""


_WELD_L2 = '<joint name="w" type="fixed"><parent link="l1"/><child link="l2"/></joint>'


def _urdf(joint_xml: str, extra: str = _WELD_L2) -> str:
    return (
        f'<robot name="r">{_LINK.format(name="base")}{_LINK.format(name="l1")}'
        f"{_LINK.format(name='l2')}{joint_xml}{extra}</robot>"
    )


def _plant_from(urdf: str, time_step=0.0, weld=True):
    plant = MultibodyPlant(time_step)
    (instance,) = make_parser(plant).AddModelsFromString(urdf, "urdf")
    if weld:
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base", instance))
    plant.Finalize()
    return plant, instance


def test_urdf_without_limits_names_the_joint():
    plant, instance = _plant_from(
        _urdf(
            '<joint name="free_spin" type="revolute"><parent link="base"/><child link="l1"/>'
            '<axis xyz="0 0 1"/></joint>'
        )
    )
    with pytest.raises(ValueError, match=r"'free_spin' has no finite position limits"):
        add_robust_viability_filter(
            DiagramBuilder(), plant, instance, dt=0.01, acceleration_limits=1.0
        )


def test_continuous_joint_is_refused_by_name_and_handled_with_limits():
    plant, instance = _plant_from(
        _urdf(
            '<joint name="wheel" type="continuous"><parent link="base"/><child link="l1"/>'
            '<axis xyz="0 0 1"/><limit effort="1" velocity="2"/></joint>'
        )
    )
    builder = DiagramBuilder()
    builder.AddSystem(plant)
    with pytest.raises(ValueError, match=r"'wheel' has no finite position limits.*position_limits"):
        add_robust_viability_filter(builder, plant, instance, dt=0.01, acceleration_limits=1.0)
    handles = add_robust_viability_filter(
        builder,
        plant,
        instance,
        dt=0.01,
        acceleration_limits=1.0,
        position_limits={"wheel": (-3.0, 3.0)},
    )
    assert handles.joints.limits.v_max[0] == 2.0


def test_floating_base_is_refused_by_name():
    plant = MultibodyPlant(0.0)
    instance = plant.AddModelInstance("free")
    plant.AddRigidBody("box", instance, SpatialInertia.SolidBoxWithMass(1.0, 0.1, 0.1, 0.1))
    plant.Finalize()
    with pytest.raises(ValueError, match=r"joint 'box' is a floating base"):
        add_robust_viability_filter(
            DiagramBuilder(), plant, instance, dt=0.01, acceleration_limits=1.0
        )


def test_mimic_joint_is_refused():
    joints = (
        '<joint name="j1" type="prismatic"><parent link="base"/><child link="l1"/>'
        '<axis xyz="1 0 0"/><limit lower="0" upper="0.04" effort="1" velocity="0.2"/></joint>'
        '<joint name="j2" type="prismatic"><parent link="base"/><child link="l2"/>'
        '<axis xyz="1 0 0"/><limit lower="0" upper="0.04" effort="1" velocity="0.2"/>'
        '<mimic joint="j1"/></joint>'
    )
    plant, instance = _plant_from(_urdf(joints, extra=""), time_step=1e-3)
    with pytest.raises(ValueError, match=r"constraint.*<mimic>"):
        add_robust_viability_filter(
            DiagramBuilder(), plant, instance, dt=0.01, acceleration_limits=1.0
        )


def test_injected_disturbance_is_an_external_force_not_clamped_by_the_efforts():
    """With ``inject_disturbance`` the plant's acceleration at the torque sample is ``a + w``
    even where ``M w`` is far beyond the UR5's efforts (the motors deliver only ``M a + bias``),
    and the actuation does not depend on ``w``. A discrete plant: it clamps the actuation at the
    efforts."""
    builder, plant, h = _robot_plant("ur5", time_step=1e-3)
    handles = add_robust_viability_filter(
        builder,
        plant,
        h.model_instance,
        dt=0.01,
        w_max=1.0,
        acceleration_limits=5.0,
        actuation="computed_torque",
        inject_disturbance=True,
    )
    builder.ExportInput(handles.desired_acceleration, "desired")
    builder.ExportInput(handles.disturbance, "w")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    w = np.array([400.0, -300.0, 200.0, 100.0, -100.0, 80.0])  # M w: hundreds of N m
    diagram.GetInputPort("desired").FixValue(context, np.zeros(6))
    diagram.GetInputPort("w").FixValue(context, w)
    simulator = Simulator(diagram, context)
    simulator.Initialize()  # samples M(q) and the bias
    plant_context = plant.GetMyContextFromRoot(context)
    torque = handles.computed_torque
    torque_context = torque.GetMyContextFromRoot(context)
    force = torque.GetOutputPort("disturbance_force").Eval(torque_context)
    effort = robots.urdf_limits("ur5").effort
    assert np.any(np.abs(force) > 2.0 * effort)  # the motors could not have delivered it
    a = handles.acceleration.Eval(handles.filter.GetMyContextFromRoot(context)).copy()
    v0 = plant.GetVelocities(plant_context).copy()
    simulator.AdvanceTo(1e-3)  # one step of the plant, inside one servo period
    vdot = (plant.GetVelocities(plant_context) - v0) / 1e-3
    # One implicit step: a + w up to the step's first-order error.
    np.testing.assert_allclose(vdot, a + w, rtol=2e-2, atol=0.5)
    actuation = torque.GetOutputPort("actuation").Eval(torque_context)
    diagram.GetInputPort("w").FixValue(context, np.zeros(6))
    np.testing.assert_array_equal(torque.GetOutputPort("actuation").Eval(torque_context), actuation)
    with pytest.raises(ValueError, match="inject_disturbance=True needs actuation"):
        add_robust_viability_filter(
            DiagramBuilder(), plant, h.model_instance, dt=0.01, inject_disturbance=True
        )
