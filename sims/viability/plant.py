"""The acceleration-level plant station of the viability studies: one helper, one contract.

:func:`add_acceleration_plant` adds the plant a viability filter drives and returns
:class:`AccelerationPlant`: ``(state output [q, v], acceleration input, disturbance input,
plant)``, whichever plant it is:

* ``ideal``: the thesis setting ``q'' = a + w`` (:class:`IdealAccelerationPlant`), ``a`` and ``w``
  held over each control period;
* ``multibody``: a real ``MultibodyPlant`` (the one-link joint of ``models/single_joint.sdf`` or
  Baxter's 14 arm joints) driven by :class:`InverseDynamicsTorque`, whose torque realizes
  ``a + w`` at its sample instants.

Used by the single-joint study (``joint.py``), the Baxter studies (``arm.py``) and the arm of the
arm-hand study; :class:`DisturbanceParams` and :class:`MultibodyParams` are the parameters the
Baxter studies share.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import MeshcatVisualizer
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.framework import DiagramBuilder, InputPort, OutputPort
from robust_dexterity.models import baxter
from robust_dexterity.models.checks import check_count, check_positive, check_range
from robust_dexterity.models.single_joint import add_single_joint
from robust_dexterity.synthesis.viability import DISTURBANCES, JointLimits, discrete_time_condition
from robust_dexterity.systems.acceleration_plant import (
    IdealAccelerationPlant,
    InverseDynamicsTorque,
)
from robust_dexterity.systems.mounted_hand import ArmComputedTorque

PLANTS = ("ideal", "multibody")


@dataclass
class DisturbanceParams:
    """The disturbance on every arm joint: ``w_max = ratio * a_max`` (Sec. 2.4: alpha = 1/3).

    ``cap_to_admissible``: joints whose discrete-time condition (2.28) admits less than ``ratio``
    get their admissible ratio instead (reported in the results). At ``dt = 0.05 s`` the elbow
    joints e0, e1 (``v_max = 1.5``, ``a_max = 30``) admit no disturbance at all
    (``v_max = dt a_max`` exactly), contrary to the thesis' "conditions verified". Without the cap
    the robust filter refuses the scenario with a ``ValueError``.
    """

    kind: str = "sign"  # random | max | min | sign (velocity-sign adversary, Figs. 2.18-2.23)
    ratio: float = 1.0 / 3.0  # alpha of (2.28)
    cap_to_admissible: bool = True
    seed: int = 0  # for kind = "random"
    # The disturbance actually injected is this fraction of the w_max the filter is told about:
    # < 1 leaves the filter a margin for model error (the multibody gap), 1 is the thesis test.
    injected_fraction: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in DISTURBANCES:
            raise ValueError(f"disturbance = {self.kind!r}; valid: {', '.join(DISTURBANCES)}")
        check_range("disturbance ratio", self.ratio, 0.0, 1.0, open_high=True)
        check_range("injected_fraction", self.injected_fraction, 0.0, 1.0)
        check_count("disturbance seed", self.seed, minimum=0)

    def w_max(self, limits: JointLimits, dt: float) -> tuple[np.ndarray, list[str]]:
        """Per-joint ``w_max`` and the names of the joints whose ratio was capped."""
        ratio = np.full(limits.n_joints, self.ratio)
        capped: list[str] = []
        if self.cap_to_admissible:
            admissible = np.maximum(discrete_time_condition(limits, dt).admissible_ratio, 0.0)
            low = admissible < ratio
            ratio = np.where(low, admissible, ratio)
            capped = [baxter.ARM_JOINT_NAMES[i] for i in np.flatnonzero(low)]
        return ratio * limits.a_max, capped


def _default_plant_config() -> MultibodyPlantConfig:
    # stiction_tolerance: MultibodyPlant's own default (the config's is 1e-4), as before the
    # config was nested; the other fields' defaults equal the plant's.
    return MultibodyPlantConfig(time_step=1e-3, stiction_tolerance=1e-3)


def _default_simulator_config() -> SimulatorConfig:
    # What ResetIntegratorFromFlags(simulator, "runge_kutta3", 1e-3) set up before.
    return SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=1e-3, accuracy=1e-3)


@dataclass
class MultibodyParams:
    """The real-plant run, with Drake's own configs: ``plant`` (``MultibodyPlantConfig``, applied
    by ``AddMultibodyPlant``) with ``time_step = 0`` a continuous plant, integrated as
    ``simulator`` says (``SimulatorConfig``, applied by ``ApplySimulatorConfig``:
    error-controlled RK3 with steps up to 1 ms); ``time_step > 0`` a discrete plant (then
    ``simulator`` is not used). A discrete plant samples its input at the same instant the
    filter updates, and Drake's simultaneous discrete updates read the old command: the first
    plant step of each period still applies the previous torque (measured in docs/baxter.md)."""

    # Discrete plant of 1 ms, as on a real controller loop.
    plant: MultibodyPlantConfig = field(default_factory=_default_plant_config)
    simulator: SimulatorConfig = field(default_factory=_default_simulator_config)
    log_period: float = 1e-3  # s, violations on the real plant are measured on these samples
    # Period at which the inverse-dynamics torque is recomputed from the held acceleration.
    # None: once per control period (the torque is held, as the thesis' controller would); a
    # servo rate such as 1e-3 keeps the real acceleration close to a + w throughout the period.
    torque_period: float | None = None

    def __post_init__(self) -> None:
        check_positive(
            "multibody.plant.time_step (0: continuous plant)",
            self.plant.time_step,
            "s",
            allow_zero=True,
        )
        check_positive("multibody.simulator.max_step_size", self.simulator.max_step_size, "s")
        check_positive("log_period", self.log_period, "s")
        if self.torque_period is not None:
            check_positive("torque_period (or None)", self.torque_period, "s")


def fixed_step_rk2(dt: float) -> SimulatorConfig:
    """Fixed-step RK2 with the control period as step: exact for an acceleration constant over
    each period (the ideal plant, the one-link joint)."""
    return SimulatorConfig(
        integration_scheme="runge_kutta2", max_step_size=dt, use_error_control=False
    )


@dataclass
class AccelerationPlant:
    """What :func:`add_acceleration_plant` returns: the station's ports and its plant."""

    kind: str  # "ideal" or "multibody"
    state: OutputPort  # [q, v]
    acceleration: InputPort  # a, held by the caller over the control period
    disturbance: InputPort  # w, added to a
    plant: IdealAccelerationPlant | MultibodyPlant
    # Multibody: the plant's real generalized accelerations (to measure the gap to a + w).
    real_acceleration: OutputPort | None = None


def check_plant_kind(kind: str) -> None:
    if kind not in PLANTS:
        raise ValueError(f"plant = {kind!r}; valid: {', '.join(PLANTS)}")


def single_joint_model(plant: MultibodyPlant) -> None:
    """The one-link joint of ``models/single_joint.sdf``; it turns about the vertical, so neither
    gravity nor Coriolis terms act and a held torque gives exactly the held acceleration."""
    add_single_joint(plant)
    plant.Finalize()


def baxter_arm_model(simplified_visuals: bool = False) -> Callable[[MultibodyPlant], None]:
    """Baxter with its 14 arm joints, velocities in ``ARM_JOINT_NAMES`` order (checked)."""

    def add(plant: MultibodyPlant) -> None:
        handles = baxter.add_baxter(plant, simplified_visuals=simplified_visuals)
        if not np.array_equal(handles.velocity_indices, np.arange(baxter.NUM_ARM_JOINTS)):
            raise RuntimeError("the Baxter plant's velocities are not in ARM_JOINT_NAMES order")

    return add


def add_acceleration_plant(
    builder: DiagramBuilder,
    kind: str,
    *,
    q0,
    v0=None,
    model: Callable[[MultibodyPlant], None] = single_joint_model,
    plant_config: MultibodyPlantConfig | None = None,
    torque_period: float = 0.1,
    meshcat=None,
    name: str = "acceleration_plant",
) -> AccelerationPlant:
    """Adds the ``ideal`` or ``multibody`` plant of ``len(q0)`` joints starting at ``(q0, v0)``.

    ``multibody``: ``model(plant)`` adds and finalizes the model (:func:`single_joint_model`,
    :func:`baxter_arm_model`) on a plant made by ``AddMultibodyPlant(plant_config)`` (default: a
    continuous plant); the inverse-dynamics torque
    is recomputed every ``torque_period`` (s) from the held ``a + w`` and the sampled state;
    ``meshcat`` shows the plant. The default velocities are zero (a nonzero ``v0`` on the
    multibody plant is set in the simulator's context by the caller).
    """
    check_plant_kind(kind)
    q0 = np.atleast_1d(np.asarray(q0, dtype=float))
    if kind == "ideal":
        ideal = builder.AddNamedSystem(name, IdealAccelerationPlant(q0.size, q0=q0, v0=v0))
        return AccelerationPlant(
            kind,
            ideal.GetOutputPort("state"),
            ideal.GetInputPort("acceleration"),
            ideal.GetInputPort("disturbance"),
            ideal,
        )
    config = plant_config or MultibodyPlantConfig(time_step=0.0, stiction_tolerance=1e-3)
    plant, scene_graph = AddMultibodyPlant(config, builder)
    model(plant)
    plant.SetDefaultPositions(q0)
    torque = builder.AddNamedSystem(
        "inverse_dynamics_torque", InverseDynamicsTorque(plant, torque_period)
    )
    builder.Connect(plant.get_state_output_port(), torque.GetInputPort("state"))
    builder.Connect(torque.GetOutputPort("actuation"), plant.get_actuation_input_port())
    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    return AccelerationPlant(
        kind,
        plant.get_state_output_port(),
        torque.GetInputPort("acceleration"),
        torque.GetInputPort("disturbance"),
        plant,
        plant.get_generalized_acceleration_output_port(),
    )


def check_divides(name: str, period: float, dt: float) -> None:
    """A sampling period that must divide the control period ``dt``."""
    if not math.isclose(dt / period, round(dt / period), rel_tol=1e-9):
        raise ValueError(f"{name} = {period} must divide the control period dt = {dt}")


def add_arm_torque_loop(
    builder: DiagramBuilder, plant: MultibodyPlant, arm: baxter.BaxterHandles, torque_period: float
) -> AccelerationPlant:
    """The same station on a plant that holds more than Baxter (the arm carrying the hand): the
    arm's ``[q, v]`` from the per-instance state port of Baxter's model instance (exactly its 14
    arm joints), and :class:`ArmComputedTorque` (``M[arm, arm] (a + w) + bias[arm]`` of the whole
    plant, so the load the arm carries is in its torque) into Baxter's per-instance actuation
    port. Other instances' actuation goes to the plant's full actuation port (Drake sums both)."""
    if plant.num_velocities(arm.model_instance) != baxter.NUM_ARM_JOINTS:
        raise RuntimeError(
            f"Baxter's model instance has {plant.num_velocities(arm.model_instance)} velocities, "
            f"expected its {baxter.NUM_ARM_JOINTS} arm joints"
        )
    torque = builder.AddNamedSystem(
        "arm_computed_torque", ArmComputedTorque(plant, arm.velocity_indices, torque_period)
    )
    builder.Connect(plant.get_state_output_port(), torque.GetInputPort("state"))
    builder.Connect(
        torque.GetOutputPort("arm_actuation"), plant.get_actuation_input_port(arm.model_instance)
    )
    return AccelerationPlant(
        "multibody",
        plant.get_state_output_port(arm.model_instance),
        torque.GetInputPort("acceleration"),
        torque.GetInputPort("disturbance"),
        plant,
        None,
    )
