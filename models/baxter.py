"""The real Baxter (Rethink Robotics) from the ``example-robot-data`` package, ready for Drake.

The URDF needs five changes before Drake can use it the way the viability tests do (Sec. 2.4.2):

1. Its two ``.DAE`` collision meshes (torso, pedestal) do not parse in Drake (collision meshes
   must be .obj/.vtk/.gltf); they are dropped. Both bodies are welded to the world and nothing
   here collides, so no physics is lost. The ``.DAE`` *visual* meshes stay: they render in Meshcat.
2. Only the 14 arm joints move: the head pan and the four gripper finger joints become ``fixed``
   (welded at zero) and their ``<transmission>``/``<mimic>`` tags go with them.
3. The left arm's elements are listed first, so the plant's q and v follow ``ARM_JOINT_NAMES``.
4. The arm joints have no actuators in the URDF: :func:`add_baxter` adds one per arm joint before
   ``Finalize()``.
5. The root link ``base`` is welded to the world (Baxter stands on its pedestal).

The cleaned URDF is rebuilt in memory at load time (``Parser.AddModelsFromString``); the package
files are never modified and no copy is written to disk.

Baxter has two 7-joint arms (14 joints), not the "6-DoF" of the thesis text. Joint order used
everywhere in this project: the left arm s0..w2, then the right arm s0..w2 (``ARM_JOINT_NAMES``);
"joint 0" of the thesis tests is ``left_s0``.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from functools import cache
from pathlib import Path

import numpy as np
import yaml
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, Joint, JointActuator, ModelInstanceIndex
from robust_dexterity.models import MODELS_DIR, example_robot_data_dir, make_parser
from robust_dexterity.models.checks import check_positive
from robust_dexterity.models.mesh_simplify import simplified_copy
from robust_dexterity.models.urdf_cleanup import UrdfCleanup, clean_urdf, read_urdf_limits

URDF_RELATIVE_PATH = "robots/baxter_description/urdf/baxter.urdf"
LIMITS_YAML = MODELS_DIR / "baxter_limits.yaml"

ARM_SIDES = ("left", "right")
ARM_JOINT_SUFFIXES = ("s0", "s1", "e0", "e1", "w0", "w1", "w2")
LEFT_ARM_JOINT_NAMES = tuple(f"left_{s}" for s in ARM_JOINT_SUFFIXES)
RIGHT_ARM_JOINT_NAMES = tuple(f"right_{s}" for s in ARM_JOINT_SUFFIXES)
ARM_JOINT_NAMES = LEFT_ARM_JOINT_NAMES + RIGHT_ARM_JOINT_NAMES
NUM_ARM_JOINTS = len(ARM_JOINT_NAMES)

# Frames at the gripper tips (URDF links ``left_gripper``/``right_gripper``, 13.3 cm beyond the
# gripper base): the end effectors of the Cartesian tests.
END_EFFECTOR_FRAME_NAMES = {"left": "left_gripper", "right": "right_gripper"}
BASE_LINK_NAME = "base"


def baxter_urdf_path() -> Path:
    path = example_robot_data_dir() / URDF_RELATIVE_PATH
    if not path.is_file():
        raise RuntimeError(f"example-robot-data has no Baxter URDF at {URDF_RELATIVE_PATH}")
    return path


def _is_left(name: str) -> bool:
    return name.startswith(("left_", "l_gripper"))


@cache
def _cleaned_urdf(collision_geometry: bool) -> tuple[str, UrdfCleanup]:
    robot = ET.parse(baxter_urdf_path()).getroot()
    # Left-arm elements first (stable otherwise): Drake numbers the arm chains in the order
    # their links appear, so q and v come out in ARM_JOINT_NAMES order and no index
    # permutation is needed anywhere.
    cleanup = clean_urdf(
        robot,
        ARM_JOINT_NAMES,
        collision_geometry=collision_geometry,
        order_key=lambda e: 0 if _is_left(e.get("name", "")) else 1,
    )
    return ET.tostring(robot, encoding="unicode"), cleanup


def cleaned_baxter_urdf(
    collision_geometry: bool = True, *, simplified_visuals: bool = False
) -> tuple[str, UrdfCleanup]:
    """The Baxter URDF text with the fixes listed in the module docstring, and what was changed.

    ``collision_geometry=False`` also drops the remaining (primitive) collision shapes.
    ``simplified_visuals=True`` points every visual mesh at a coarser copy
    (``models.mesh_simplify``: ~1/10 of the bytes), for replays of bounded size.
    """
    text, cleanup = _cleaned_urdf(bool(collision_geometry))
    if simplified_visuals:
        text = _with_simplified_visuals(text)
    return text, cleanup


@cache
def _with_simplified_visuals(text: str) -> str:
    robot = ET.fromstring(text)
    prefix = "package://example-robot-data/"
    for mesh in robot.iterfind("link/visual/geometry/mesh"):
        filename = mesh.get("filename", "")
        if filename.startswith(prefix) and filename.lower().endswith(".dae"):
            source = example_robot_data_dir() / filename[len(prefix) :]
            mesh.set("filename", simplified_copy(source).as_uri())
    return ET.tostring(robot, encoding="unicode")


@dataclasses.dataclass(frozen=True)
class UrdfJointLimits:
    """Limits of the 14 arm joints as the URDF states them (``ARM_JOINT_NAMES`` order)."""

    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    effort: np.ndarray


@cache
def urdf_arm_joint_limits() -> UrdfJointLimits:
    """Position [rad], velocity [rad/s] and effort [N m] limits of the arm joints (URDF)."""
    urdf = read_urdf_limits(baxter_urdf_path(), ARM_JOINT_NAMES)
    return UrdfJointLimits(urdf.q_min, urdf.q_max, urdf.v_max, urdf.effort)


@dataclasses.dataclass(frozen=True)
class AccelerationLimits:
    a_max: np.ndarray  # [rad/s^2], ARM_JOINT_NAMES order
    source: str


def load_acceleration_limits(path: Path = LIMITS_YAML) -> AccelerationLimits:
    """Per-joint acceleration limits from the YAML config (same values for both arms)."""
    data = yaml.safe_load(Path(path).read_text())
    per_suffix = data.get("acceleration_limits") if isinstance(data, dict) else None
    if not isinstance(per_suffix, dict):
        raise ValueError(f"{path}: expected a mapping 'acceleration_limits: {{s0: ..., ...}}'")
    missing = [s for s in ARM_JOINT_SUFFIXES if s not in per_suffix]
    if missing:
        raise ValueError(f"{path}: acceleration_limits lacks joints {missing}")
    values = np.array(
        [
            check_positive(f"{path}: acceleration limit {s}", per_suffix[s], "rad/s^2")
            for s in ARM_JOINT_SUFFIXES
        ]
    )
    return AccelerationLimits(np.tile(values, len(ARM_SIDES)), str(data.get("source", "")))


@dataclasses.dataclass(frozen=True)
class ArmLimits:
    """Position [rad], velocity [rad/s] and acceleration [rad/s^2] limits of the 14 arm joints
    (``ARM_JOINT_NAMES`` order): plain data; ``synthesis.viability.JointLimits.from_limits`` makes
    the validated limits of the filter from it."""

    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray


def baxter_arm_limits(path: Path = LIMITS_YAML) -> ArmLimits:
    """The limits of the 14 arm joints: q and v from the URDF, a_max from the YAML config."""
    urdf = urdf_arm_joint_limits()
    return ArmLimits(
        q_min=urdf.q_min.copy(),
        q_max=urdf.q_max.copy(),
        v_max=urdf.v_max.copy(),
        a_max=load_acceleration_limits(path).a_max,
    )


@dataclasses.dataclass(frozen=True)
class BaxterHandles:
    """What a diagram needs from an added Baxter, in ``ARM_JOINT_NAMES`` order."""

    model_instance: ModelInstanceIndex
    arm_joints: tuple[Joint, ...]
    arm_actuators: tuple[JointActuator, ...]
    end_effector_frames: dict[str, Frame]
    # q_arm = q_plant[position_indices], v_arm = v_plant[velocity_indices]; valid after Finalize().
    position_indices: np.ndarray
    velocity_indices: np.ndarray


def add_baxter(
    plant: MultibodyPlant,
    *,
    enforce_position_limits: bool = False,
    effort_limits: bool = False,
    collision_geometry: bool = False,
    simplified_visuals: bool = False,
    finalize: bool = True,
) -> BaxterHandles:
    """Adds Baxter (base welded to the world, 14 actuated arm joints) to ``plant``.

    ``enforce_position_limits=False`` (default) removes the URDF joint limits from the *plant* so a
    discrete plant does not stop the joints itself: the viability tests measure how far each
    filter lets a joint go past its limits, as the thesis does ("bounds are allowed to be
    violated", Sec. 2.4.2). The limits stay available from :func:`urdf_arm_joint_limits`.
    ``effort_limits=False`` (default) gives the actuators no torque saturation, for the same
    reason: the thesis model has acceleration limits only; the URDF efforts are reported instead.
    ``simplified_visuals=True`` shows coarser copies of the visual meshes (see
    :func:`cleaned_baxter_urdf`), which keeps Meshcat replays small.
    ``collision_geometry=False`` (default) registers no collision shapes: the viability tests model
    no contact (the thesis neither), and a self-contact of the two arms would be an artefact.
    """
    if plant.is_finalized():
        raise ValueError("add_baxter needs a plant that is not finalized yet")
    urdf_text, _ = cleaned_baxter_urdf(collision_geometry, simplified_visuals=simplified_visuals)
    parser = make_parser(plant)
    (model_instance,) = parser.AddModelsFromString(urdf_text, "urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(BASE_LINK_NAME, model_instance))

    urdf = urdf_arm_joint_limits()
    joints, actuators = [], []
    for i, name in enumerate(ARM_JOINT_NAMES):
        joint = plant.GetJointByName(name, model_instance)
        if not enforce_position_limits:
            joint.set_position_limits([-np.inf], [np.inf])
        effort = float(urdf.effort[i]) if effort_limits else np.inf
        actuators.append(plant.AddJointActuator(f"{name}_motor", joint, effort_limit=effort))
        joints.append(joint)

    frames = {
        side: plant.GetFrameByName(frame, model_instance)
        for side, frame in END_EFFECTOR_FRAME_NAMES.items()
    }
    if finalize:
        plant.Finalize()
    return _handles(plant, model_instance, joints, actuators, frames)


def _handles(plant, model_instance, joints, actuators, frames) -> BaxterHandles:
    if plant.is_finalized():
        position_indices = np.array([j.position_start() for j in joints])
        velocity_indices = np.array([j.velocity_start() for j in joints])
    else:
        position_indices = velocity_indices = np.array([], dtype=int)
    return BaxterHandles(
        model_instance=model_instance,
        arm_joints=tuple(joints),
        arm_actuators=tuple(actuators),
        end_effector_frames=frames,
        position_indices=position_indices,
        velocity_indices=velocity_indices,
    )


def baxter_handles(plant: MultibodyPlant, model_instance: ModelInstanceIndex) -> BaxterHandles:
    """Handles of a Baxter already added (and finalized) with :func:`add_baxter`."""
    if not plant.is_finalized():
        raise ValueError("baxter_handles needs a finalized plant")
    joints = [plant.GetJointByName(n, model_instance) for n in ARM_JOINT_NAMES]
    actuators = [
        plant.GetJointActuatorByName(f"{n}_motor", model_instance) for n in ARM_JOINT_NAMES
    ]
    frames = {
        side: plant.GetFrameByName(frame, model_instance)
        for side, frame in END_EFFECTOR_FRAME_NAMES.items()
    }
    return _handles(plant, model_instance, joints, actuators, frames)


def arm_actuation_matrix(plant: MultibodyPlant, handles: BaxterHandles) -> np.ndarray:
    """The plant's actuation matrix in arm-joint order (identity when every arm joint has exactly
    one actuator and nothing else is actuated)."""
    B = plant.MakeActuationMatrix()
    return B[np.ix_(handles.velocity_indices, [a.input_start() for a in handles.arm_actuators])]


def default_arm_configuration() -> np.ndarray:
    """A neutral pose inside every joint's limits (the middle of each range, arms slightly bent)."""
    urdf = urdf_arm_joint_limits()
    return 0.5 * (urdf.q_min + urdf.q_max)
