"""The arm-hand scenario's parameters (each loadable from YAML with Drake's ``yaml_load_typed``):
the arm's task (:class:`ArmMotionParams`), the hand's task (:class:`HandTaskParams`) and the whole
scenario (:class:`ArmHandParams`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pydrake.multibody.plant import MultibodyPlantConfig
from robust_dexterity.models.checks import check_finite, check_positive
from robust_dexterity.models.hand import ContactMaterial
from robust_dexterity.sims.viability.plant import DisturbanceParams
from robust_dexterity.synthesis.viability import METHODS

HAND_CONTROLLERS = ("scenario", "stand_in")
BASE_COMPENSATIONS = ("commanded", "none")
# Gains of the scenario controller: synthesized (cached under <out>/gains) or the nominal one.
HAND_GAINS = ("feas", "opt", "delta", "nominal")

# ------------------------------------------------------------------------------------------------
# Parameters (each loadable from YAML with pydrake.common.yaml.yaml_load_typed)
# ------------------------------------------------------------------------------------------------


@dataclass
class ArmMotionParams:
    """The arm's task: the left gripper runs a closed path ``p0 + (a_x (1 - cos wt), a_y sin^2
    (wt), a_z (1 - cos wt) / 2)``, ``w = 2 pi / period``, orientation kept, under the task-space QP
    (2.56)/(2.57) with the Cartesian test's gains (Sec. 2.4.2)."""

    dt: float = 0.01  # s, control period (Cartesian tests, Sec. 2.4.2)
    kp: float = 10.0  # (2.57)
    kd: float = 2.0 * math.sqrt(10.0)
    postural_weight: float = 1e-3  # a of (2.56)
    amplitude: list[float] = field(default_factory=lambda: [0.15, 0.15, 0.10])  # m
    period: float = 4.0  # s
    method: str = "robust"  # bounds of the QP: naive | viability | robust
    # The velocity-sign adversary with w_max = a_max / 3 (capped to (2.28)), injected at 70 %:
    # the other 30 % is left for the real plant's gap to q'' = a + w (the hand's reaction on the
    # light wrist, the discrete plant's one-step torque delay). At 80 % a wrist joint exceeds its
    # speed limit by ~2e-3 rad/s, at 100 % left_w2 its position limit by ~5e-2 rad (docs/demo.md).
    disturbance: DisturbanceParams = field(
        default_factory=lambda: DisturbanceParams(kind="sign", injected_fraction=0.7)
    )
    # The arm's inverse-dynamics torque is recomputed at this servo period from the held
    # acceleration (as the thesis' controller runs: 1 kHz torque loop, 100 Hz QP).
    torque_period: float = 1e-3  # s

    def __post_init__(self) -> None:
        for name in ("dt", "kp", "period", "torque_period"):
            check_positive(f"arm.{name}", getattr(self, name))
        if self.method not in METHODS:
            raise ValueError(f"arm.method = {self.method!r}; valid: {', '.join(METHODS)}")
        if len(self.amplitude) != 3:
            raise ValueError(f"arm.amplitude = {self.amplitude} needs 3 entries (x, y, z in m)")


@dataclass
class HandTaskParams:
    """The hand's task: from IC1 (q_eq, x_o,eq) a smooth move by ``move`` (x, y in m, theta in rad)
    between ``start`` and ``start + move_duration``; the paper's move is 40 mm and ~11 degrees."""

    # "scenario": the paper's object-level state feedback (systems.object_controller, eqs. 3 and
    # 15) with the gain named by ``gain``, plus MountedHandCompensation (gravity, base motion);
    # "stand_in": the object-level PID of systems.mounted_hand.ObjectPDStandIn.
    controller: str = "scenario"
    # Gain of the scenario controller: "opt" | "feas" | "delta" (synthesized, cached under
    # <out>/gains) or "nominal" (sims.hand_closed_loop.nominal_gain, inside the paper's D-region).
    gain: str = "feas"  # C^Xi_opt is infeasible as the paper specifies it (docs/synthesis.md)
    move: list[float] = field(default_factory=lambda: [0.04, 0.0, math.radians(11.0)])
    start: float = 0.5  # s
    move_duration: float = 2.0  # s
    control_period: float = 1e-3  # s
    # Stand-in PID gains (our choice: 50 rad/s, critically damped, integral on the rolling
    # contacts' restoring moment), per object coordinate (x, y, theta).
    kp: list[float] = field(default_factory=lambda: [2500.0, 2500.0, 2500.0])  # 1/s^2
    kd: list[float] = field(default_factory=lambda: [100.0, 100.0, 100.0])  # 1/s
    ki: list[float] = field(default_factory=lambda: [1e4, 1e4, 5e4])  # 1/s^3
    # Stand-in's lambda of eq. (3), N: 10 N per finger, about 3.4 times the 0.3 kg object's weight,
    # so friction (0.8) holds it under gravity plus the wrist's accelerations of about 1 g.
    squeeze: float = 10.0 * math.sqrt(2.0)
    # The scenario controller's nominal normal force per contact (N), its own default
    # (systems.object_controller.ObjectControllerParams: a larger squeeze turns contact-location
    # errors into moments its D-region-limited gains resist only weakly).
    scenario_normal_force: float = 0.2
    # "Grasp kept": no stop, both contacts throughout, final position error below
    # tracking_tolerance (m); "rotation tracked": final rotation error below the second (degrees).
    tracking_tolerance: float = 0.005
    rotation_tolerance_deg: float = 2.0
    # What the scenario controller is told of the moving base (systems.mounted_hand.
    # MountedHandCompensation): "commanded" the arm's acceleration a + w as its torque loop
    # imposes it (an ideal palm accelerometer); "none" gravity and velocity terms only, the
    # fixed-base design (A.3). (The plant's measured accelerations diverge: they contain the
    # hand's own reaction on the wrist one step late, docs/demo.md.)
    base_compensation: str = "commanded"
    # Phase of the scenario controller's 1 kHz ticks, s: half a plant step after the plant and
    # the arm's QP, so its command answers an arm acceleration step in the same plant step (at 0
    # it answers one step late and the contacts slide for ~2 ms after some QP ticks).
    scenario_control_offset: float = 5e-4
    # Point contact, N/m, and SAP's relaxation time (s), written into the hand model's proximity
    # properties. Stiffer than the fixed-base closed loop's 1e4 N/m
    # (sims.hand.closed_loop.ClosedLoopConfig.contact): the squeeze here rises to ~5 N against
    # the wrist's accelerations, and a soft fingertip sinks in (0.5 mm at 1e4 N/m) and rolls on a
    # smaller radius than the controller's rolling estimate assumes; the moment error that
    # leaves, squeeze times a fraction of a millimetre, turns the object by ~10 degrees against
    # the gain's weak rotational stiffness (1.3e-3 N m/rad). At 1e5 N/m: ~1 degree (docs/demo.md).
    contact: ContactMaterial = field(
        default_factory=lambda: ContactMaterial(point_contact_stiffness=1e5, relaxation_time=0.05)
    )

    def __post_init__(self) -> None:
        if any(len(v) != 3 for v in (self.move, self.kp, self.kd, self.ki)):
            raise ValueError("hand.move, hand.kp, hand.kd and hand.ki need 3 entries (x, y, theta)")
        for name in (
            "move_duration",
            "control_period",
            "squeeze",
            "scenario_normal_force",
            "tracking_tolerance",
            "rotation_tolerance_deg",
        ):
            check_positive(f"hand.{name}", getattr(self, name))
        check_positive("hand.start", self.start, "s", allow_zero=True)
        if self.gain not in HAND_GAINS:
            raise ValueError(f"hand.gain = {self.gain!r}; valid: {', '.join(HAND_GAINS)}")
        if not (0.0 <= self.scenario_control_offset < self.control_period):
            raise ValueError(
                f"hand.scenario_control_offset = {self.scenario_control_offset} s must lie in "
                f"[0, control_period = {self.control_period} s)"
            )
        if self.base_compensation not in BASE_COMPENSATIONS:
            raise ValueError(
                f"hand.base_compensation = {self.base_compensation!r}; valid: "
                f"{', '.join(BASE_COMPENSATIONS)}"
            )
        if self.controller not in HAND_CONTROLLERS:
            raise ValueError(
                f"hand.controller = {self.controller!r}; valid: {', '.join(HAND_CONTROLLERS)}"
            )


@dataclass
class ArmHandParams:
    """The whole scenario."""

    duration: float = 6.0  # s
    # Drake's plant config (applied by AddMultibodyPlant): a discrete SAP plant of 1 ms with point
    # contact (the fingertip spheres and the object box declare no compliant hydroelastic
    # geometry, and point contact gives one force per fingertip for the cone check).
    plant: MultibodyPlantConfig = field(
        default_factory=lambda: MultibodyPlantConfig(
            time_step=1e-3,
            discrete_contact_approximation="sap",
            contact_model="point",
            stiction_tolerance=1e-3,  # MultibodyPlant's own default (the config's is 1e-4)
        )
    )
    log_period: float = 2e-3  # s
    # The palm frame H sits this far out along the left gripper frame's z axis.
    palm_offset: float = 0.02  # m
    # True: the hand plane starts horizontal (gravity normal to it, A.3); False: the plane is
    # fixed in the gripper frame (H's y along G's z), so gravity acts in the plane.
    hand_plane_level: bool = True
    arm: ArmMotionParams = field(default_factory=ArmMotionParams)
    hand: HandTaskParams = field(default_factory=HandTaskParams)
    # The hand controllers :func:`run_arm_hand` compares (each with the arm moving and still);
    # the first one's moving run is the one shown in Meshcat and in the joint-bounds figure.
    controllers: list[str] = field(default_factory=lambda: ["scenario", "stand_in"])

    def __post_init__(self) -> None:
        bad = [c for c in self.controllers if c not in HAND_CONTROLLERS]
        if bad or not self.controllers:
            raise ValueError(
                f"controllers = {self.controllers}; give one or more of {', '.join(HAND_CONTROLLERS)}"
            )
        for name in ("duration", "log_period"):
            check_positive(name, getattr(self, name), "s")
        # A continuous plant would need its own integrator; this scenario is discrete.
        check_positive("plant.time_step", self.plant.time_step, "s")
        check_finite("palm_offset", self.palm_offset, "m")
