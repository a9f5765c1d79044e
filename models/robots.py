"""Real arms from the ``example-robot-data`` package, ready for Drake: Franka Panda, UR5, Kinova
Jaco 2 (6 DOF, j2s6s200), and Baxter (through :mod:`models.baxter`).

Each is loaded the same way (:func:`add_robot`): the URDF is cleaned in memory by
:func:`models.urdf_cleanup.clean_urdf` (DAE collision meshes dropped, grippers welded,
transmissions dropped), the root link is welded to the world, and one actuator per arm joint is
added before ``Finalize()`` with the URDF's effort limit. The limits the filters use are read from
the URDF text (:func:`robot_limits`); the plant's own position limits are removed by default, so
a discrete plant does not stop a joint itself and the studies measure how far a filter lets it
go (as for Baxter, docs/baxter.md).

Acceleration limits: only the Panda's are published by its maker (Franka's datasheet:
[15, 7.5, 10, 12.5, 15, 20, 20] rad/s^2); Baxter's come from the thesis' code
(``baxter_limits.yaml``). UR5 and Kinova give none, so the studies derive them from the effort
limits (``synthesis.torque_bounds``).
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from functools import cache
from pathlib import Path

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, Joint, JointActuator, ModelInstanceIndex
from robust_dexterity.models import baxter, example_robot_data_dir, make_parser
from robust_dexterity.models.urdf_cleanup import (
    UrdfCleanup,
    UrdfLimits,
    clean_urdf,
    read_urdf_limits,
)


@dataclasses.dataclass(frozen=True)
class RobotSpec:
    """One robot of ``example-robot-data`` as the studies use it."""

    name: str
    urdf: str  # path inside example-robot-data
    joints: tuple[str, ...]  # the joints that move (all others are welded)
    base_link: str | None  # welded to the world (None: the URDF already welds it to 'world')
    end_effector: str  # frame of the Cartesian task
    acceleration_limits: tuple[float, ...] | None  # rad/s^2; None: derive from the efforts
    acceleration_source: str
    continuous_as_revolute: bool = False  # see models.urdf_cleanup
    # A pose inside every joint's limits, away from them (rad); None: the middle of each range.
    home: tuple[float, ...] | None = None

    @property
    def n_joints(self) -> int:
        return len(self.joints)


ROBOTS: dict[str, RobotSpec] = {
    "panda": RobotSpec(
        name="panda",
        urdf="robots/panda_description/urdf/panda.urdf",
        joints=tuple(f"panda_joint{i}" for i in range(1, 8)),
        base_link="panda_link0",
        end_effector="panda_hand_tcp",
        acceleration_limits=(15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0),
        acceleration_source="Franka Emika Panda datasheet, joint acceleration limits",
        home=(0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8),
    ),
    "ur5": RobotSpec(
        name="ur5",
        urdf="robots/ur_description/urdf/ur5_robot.urdf",
        joints=(
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "elbow_joint",
            "wrist_1_joint",
            "wrist_2_joint",
            "wrist_3_joint",
        ),
        base_link=None,  # the URDF's world_joint welds base_link to its 'world' link
        end_effector="tool0",
        acceleration_limits=None,
        acceleration_source="derived from the URDF effort limits",
        home=(0.0, -1.2, 1.5, -1.9, -1.57, 0.0),
    ),
    "kinova": RobotSpec(
        name="kinova",
        urdf="robots/kinova_description/robots/kinova.urdf",
        joints=tuple(f"j2s6s200_joint_{i}" for i in range(1, 7)),
        base_link="base",
        end_effector="j2s6s200_end_effector",
        acceleration_limits=None,
        acceleration_source="derived from the URDF effort limits",
        # Joints 1, 4, 6 are 'continuous' in the URDF with +-2 pi in their <limit> tags.
        continuous_as_revolute=True,
        home=(0.0, 2.9, 1.3, -2.07, 1.4, 0.0),
    ),
}
ROBOT_NAMES = (*ROBOTS, "baxter")


def robot_spec(name: str) -> RobotSpec:
    if name not in ROBOTS:
        valid = ", ".join(ROBOT_NAMES)
        raise ValueError(f"robot = {name!r}; valid: {valid} (baxter: models.baxter)")
    return ROBOTS[name]


def urdf_path(spec: RobotSpec) -> Path:
    path = example_robot_data_dir() / spec.urdf
    if not path.is_file():
        raise RuntimeError(f"example-robot-data has no URDF at {spec.urdf}")
    return path


@cache
def _cleaned(name: str, collision_geometry: bool) -> tuple[str, UrdfCleanup]:
    spec = robot_spec(name)
    root = ET.parse(urdf_path(spec)).getroot()
    cleanup = clean_urdf(
        root,
        spec.joints,
        collision_geometry=collision_geometry,
        continuous_as_revolute=spec.continuous_as_revolute,
    )
    return ET.tostring(root, encoding="unicode"), cleanup


def cleaned_urdf(name: str, collision_geometry: bool = False) -> tuple[str, UrdfCleanup]:
    """The robot's URDF text after :func:`models.urdf_cleanup.clean_urdf`, and what changed."""
    return _cleaned(name, bool(collision_geometry))


@cache
def urdf_limits(name: str) -> UrdfLimits:
    """Position, velocity and effort limits of the robot's moving joints, from its URDF."""
    if name == "baxter":
        b = baxter.urdf_arm_joint_limits()
        return UrdfLimits(baxter.ARM_JOINT_NAMES, b.q_min, b.q_max, b.v_max, b.effort)
    spec = robot_spec(name)
    return read_urdf_limits(urdf_path(spec), spec.joints)


def home_configuration(name: str) -> np.ndarray:
    """The robot's start pose (inside every limit)."""
    if name == "baxter":
        return baxter.default_arm_configuration()
    spec = robot_spec(name)
    if spec.home is not None:
        return np.array(spec.home, dtype=float)
    limits = urdf_limits(name)
    return 0.5 * (limits.q_min + limits.q_max)


def acceleration_limits(name: str) -> np.ndarray | None:
    """Published acceleration limits (rad/s^2) or None where they must be derived."""
    if name == "baxter":
        return baxter.load_acceleration_limits().a_max
    spec = robot_spec(name)
    return None if spec.acceleration_limits is None else np.array(spec.acceleration_limits)


@dataclasses.dataclass(frozen=True)
class RobotHandles:
    """What a diagram needs from an added robot (joint order of its spec)."""

    name: str
    model_instance: ModelInstanceIndex
    joints: tuple[Joint, ...]
    actuators: tuple[JointActuator, ...]
    end_effector_frame: Frame
    # URDF position limits {joint: (lower, upper)}, kept even when the plant's are removed.
    position_limits: dict[str, tuple[float, float]]


def add_robot(
    plant: MultibodyPlant,
    name: str,
    *,
    enforce_position_limits: bool = False,
    effort_limits: bool = True,
    collision_geometry: bool = False,
    finalize: bool = True,
) -> RobotHandles:
    """Adds robot ``name`` (``panda``, ``ur5``, ``kinova`` or ``baxter``) to ``plant``, base
    welded to the world, one actuator per moving joint (URDF effort limit unless
    ``effort_limits=False``).

    ``enforce_position_limits=False`` (default) removes the URDF position limits from the
    *plant* (see the module docstring); they stay in ``RobotHandles.position_limits``.
    """
    if plant.is_finalized():
        raise ValueError("add_robot needs a plant that is not finalized yet")
    limits = urdf_limits(name)
    if name == "baxter":
        b = baxter.add_baxter(
            plant,
            enforce_position_limits=enforce_position_limits,
            effort_limits=effort_limits,
            collision_geometry=collision_geometry,
            finalize=finalize,
        )
        frame = b.end_effector_frames["left"]
        instance, joints, actuators = b.model_instance, b.arm_joints, b.arm_actuators
    else:
        spec = robot_spec(name)
        text, _ = cleaned_urdf(name, collision_geometry)
        (instance,) = make_parser(plant).AddModelsFromString(text, "urdf")
        if spec.base_link is not None:
            base = plant.GetFrameByName(spec.base_link, instance)
            plant.WeldFrames(plant.world_frame(), base)
        joints, actuators = [], []
        for i, joint_name in enumerate(spec.joints):
            joint = plant.GetJointByName(joint_name, instance)
            if not enforce_position_limits:
                joint.set_position_limits([-np.inf], [np.inf])
            effort = float(limits.effort[i]) if effort_limits else np.inf
            actuators.append(plant.AddJointActuator(f"{joint_name}_motor", joint, effort))
            joints.append(joint)
        frame = plant.GetFrameByName(spec.end_effector, instance)
        if finalize:
            plant.Finalize()
    position_limits = {
        n: (float(lo), float(hi))
        for n, lo, hi in zip(limits.names, limits.q_min, limits.q_max, strict=True)
    }
    return RobotHandles(
        name=name,
        model_instance=instance,
        joints=tuple(joints),
        actuators=tuple(actuators),
        end_effector_frame=frame,
        position_limits=position_limits,
    )


def end_effector_frame_name(name: str) -> str:
    if name == "baxter":
        return baxter.END_EFFECTOR_FRAME_NAMES["left"]
    return robot_spec(name).end_effector
