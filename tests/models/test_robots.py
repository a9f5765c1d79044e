"""Panda, UR5 and Kinova from example-robot-data load in Drake with the shared URDF cleanup."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from robust_dexterity.models import robots
from robust_dexterity.models.urdf_cleanup import clean_urdf


@pytest.mark.parametrize("name", ["panda", "ur5", "kinova"])
def test_each_robot_loads_with_its_joints_actuators_and_limits(name):
    plant = MultibodyPlant(0.0)
    h = robots.add_robot(plant, name)
    spec = robots.robot_spec(name)
    assert plant.num_velocities() == spec.n_joints == len(h.actuators)
    assert [j.velocity_start() for j in h.joints] == list(range(spec.n_joints))
    limits = robots.urdf_limits(name)
    np.testing.assert_array_equal(plant.GetEffortUpperLimits(), limits.effort)
    q0 = robots.home_configuration(name)
    assert np.all(limits.q_min < q0) and np.all(q0 < limits.q_max)
    # Plant position limits removed by default (violations are measured, not prevented).
    assert np.all(np.isinf(plant.GetPositionUpperLimits()))
    assert plant.HasFrameNamed(robots.end_effector_frame_name(name))


def test_kinova_cleanup_makes_continuous_joints_revolute_and_fixes_its_material():
    text, cleanup = robots.cleaned_urdf("kinova")
    assert cleanup.continuous_made_revolute == (
        "j2s6s200_joint_1",
        "j2s6s200_joint_4",
        "j2s6s200_joint_6",
    )
    assert cleanup.dropped_collision_meshes  # the DAE collision meshes Drake refuses
    root = ET.fromstring(text)
    assert not [c for c in root.iter("collision")]
    assert "j2s6s200_joint_finger_1" in cleanup.welded_joints or all(
        j.get("type") == "fixed" for j in root.findall("joint") if "finger" in j.get("name")
    )


def test_a_kept_mimic_joint_is_refused_by_name():
    root = ET.fromstring(
        '<robot name="r"><link name="a"/><link name="b"/>'
        '<joint name="m" type="prismatic"><parent link="a"/><child link="b"/>'
        '<mimic joint="x"/></joint></robot>'
    )
    with pytest.raises(ValueError, match="joint 'm' mimics another joint"):
        clean_urdf(root, ["m"])


def test_unknown_robot_and_joint_names():
    with pytest.raises(ValueError, match="robot = 'iiwa'; valid: panda, ur5, kinova, baxter"):
        robots.robot_spec("iiwa")
    with pytest.raises(ValueError, match="has no joints"):
        clean_urdf(ET.fromstring('<robot name="r"><link name="a"/></robot>'), ["nope"])
