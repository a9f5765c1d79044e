"""The Baxter model: loads in Drake, 14 actuated arm joints, limits from the URDF and the YAML."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from pydrake.geometry import SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from robust_dexterity.models import baxter
from robust_dexterity.synthesis.viability import JointLimits


@pytest.fixture(scope="module")
def plant_and_handles():
    # Keep the SceneGraph alive as long as the plant: the plant only holds a pointer to it.
    plant, scene_graph = MultibodyPlant(time_step=0.0), SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    handles = baxter.add_baxter(plant)
    yield plant, handles
    del scene_graph


def test_raw_urdf_collision_meshes_fail_and_cleaned_urdf_loads():
    # The reason for the cleanup: Drake refuses the raw file's DAE collision meshes.
    from robust_dexterity.models import make_parser

    # The meshes are only read when the plant registers geometry with a SceneGraph.
    raw, scene_graph = MultibodyPlant(time_step=0.0), SceneGraph()
    raw.RegisterAsSourceForSceneGraph(scene_graph)
    with pytest.raises(RuntimeError, match=r"(?i)\.dae"):
        make_parser(raw).AddModels(str(baxter.baxter_urdf_path()))

    text, cleanup = baxter.cleaned_baxter_urdf()
    assert cleanup.dropped_collision_meshes == (
        "base_link_collision.DAE",
        "pedestal_link_collision.DAE",
    )
    robot = ET.fromstring(text)
    collision_meshes = [m.get("filename") for c in robot.iter("collision") for m in c.iter("mesh")]
    assert not any(f.lower().endswith(".dae") for f in collision_meshes)
    # Visual DAE meshes are kept (they render).
    visual = [m.get("filename") for v in robot.iter("visual") for m in v.iter("mesh")]
    assert any(f.lower().endswith(".dae") for f in visual)


def test_fourteen_actuated_arm_joints_and_welded_base(plant_and_handles):
    plant, handles = plant_and_handles
    assert plant.num_positions() == plant.num_velocities() == 14
    assert plant.num_actuators() == 14
    assert [j.name() for j in handles.arm_joints] == list(baxter.ARM_JOINT_NAMES)
    assert baxter.ARM_JOINT_NAMES[0] == "left_s0"
    np.testing.assert_array_equal(baxter.arm_actuation_matrix(plant, handles), np.eye(14))
    # Plant order is the project's arm order (left arm first): no permutation anywhere.
    np.testing.assert_array_equal(handles.position_indices, np.arange(14))
    np.testing.assert_array_equal(handles.velocity_indices, np.arange(14))
    # Welded base: the torso does not move under gravity.
    context = plant.CreateDefaultContext()
    torso = plant.GetBodyByName("torso", handles.model_instance)
    assert np.allclose(
        plant.EvalBodyPoseInWorld(context, torso).translation(), [0, 0, 0], atol=1e-12
    )
    for frame in handles.end_effector_frames.values():
        assert frame.name() in baxter.END_EFFECTOR_FRAME_NAMES.values()


def test_limits_come_from_the_urdf_and_the_yaml():
    urdf = baxter.urdf_arm_joint_limits()
    robot = ET.parse(baxter.baxter_urdf_path()).getroot()
    limit = {j.get("name"): j.find("limit") for j in robot.iter("joint")}
    for i, name in enumerate(baxter.ARM_JOINT_NAMES):
        assert urdf.q_min[i] == float(limit[name].get("lower"))
        assert urdf.q_max[i] == float(limit[name].get("upper"))
        assert urdf.v_max[i] == float(limit[name].get("velocity"))
    # Spot values of the real robot: s0 is +-97.5 deg, shoulders/elbows 1.5 rad/s, wrists 4 rad/s.
    assert urdf.q_max[0] == pytest.approx(1.70167993878)
    np.testing.assert_array_equal(urdf.v_max[:7], [1.5, 1.5, 1.5, 1.5, 4.0, 4.0, 4.0])

    accel = baxter.load_acceleration_limits()
    np.testing.assert_array_equal(accel.a_max[:7], [12, 2, 30, 30, 30, 30, 30])
    np.testing.assert_array_equal(accel.a_max[7:], accel.a_max[:7])
    assert "thesis" in accel.source


def test_bad_acceleration_yaml_is_a_clear_error(tmp_path):
    path = tmp_path / "limits.yaml"
    path.write_text(
        "acceleration_limits: {s0: 12, s1: -2, e0: 30, e1: 30, w0: 30, w1: 30, w2: 30}\n"
    )
    with pytest.raises(ValueError, match="s1"):
        baxter.load_acceleration_limits(path)
    path.write_text("acceleration_limits: {s0: 12}\n")
    with pytest.raises(ValueError, match="lacks"):
        baxter.load_acceleration_limits(path)


def test_plant_does_not_enforce_position_limits_by_default(plant_and_handles):
    _, handles = plant_and_handles
    for joint in handles.arm_joints:
        assert joint.position_upper_limits()[0] == np.inf
    limited = MultibodyPlant(time_step=0.001)
    handles = baxter.add_baxter(limited, enforce_position_limits=True, effort_limits=True)
    assert handles.arm_joints[0].position_upper_limits()[0] == pytest.approx(1.70167993878)
    assert handles.arm_actuators[0].effort_limit() == 50.0


def test_loads_with_its_primitive_collision_shapes():
    plant, scene_graph = MultibodyPlant(time_step=0.001), SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    baxter.add_baxter(plant, collision_geometry=True)
    assert len(plant.GetCollisionGeometriesForBody(plant.GetBodyByName("left_wrist"))) > 0
    assert len(plant.GetVisualGeometriesForBody(plant.GetBodyByName("torso"))) > 0
    assert not plant.GetCollisionGeometriesForBody(plant.GetBodyByName("torso"))


def test_arm_limits_for_the_viability_bounds():
    limits = JointLimits.from_limits(baxter.baxter_arm_limits())
    urdf = baxter.urdf_arm_joint_limits()
    assert limits.n_joints == baxter.NUM_ARM_JOINTS == 14
    np.testing.assert_array_equal(limits.q_max, urdf.q_max)
    np.testing.assert_array_equal(limits.v_max, urdf.v_max)
    np.testing.assert_array_equal(limits.a_max, baxter.load_acceleration_limits().a_max)
