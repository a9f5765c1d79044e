"""The scenario neither source has: Baxter's left arm, under the robust viability filter and moving
in task space with disturbances, carries the planar two-finger hand on its wrist while the hand
moves the object (paper Sec. IV-D's move: 40 mm along x with an 11 degree turn).

One discrete MultibodyPlant (SAP, point contact) holds both: Baxter (model instance ``baxter``), the
two fingers and the object (instances ``finger_1``, ``finger_2``, ``object``) whose base frames are
welded to a ``hand_palm`` frame fixed on the left gripper, and whose object sits on a planar joint
in that palm frame (the hand's plane moves with the wrist).

* Arm: ``TaskSpaceViabilityQP`` (2.56) drives the left gripper along a closed path, its bounds
  the robust viability bounds of Alg. 3-4 (as in ``RobustViabilityFilter``); a held disturbance
  ``w`` (velocity-sign adversary, ``w_max = a_max / 3`` capped to (2.28)) is added;
  ``ArmComputedTorque`` turns ``a + w`` into the arm's torques on the combined plant.
* Hand: ``hand.controller = "scenario"``, the paper's object-level state feedback
  (``systems.object_controller.ObjectStateFeedback``, eqs. 3 and 15) plus
  ``MountedHandCompensation``: the inverse dynamics of the fingers and the object relative to the
  palm under gravity and the arm's motion (``hand.base_compensation = "commanded"``: the arm's
  acceleration a + w), on the fingers directly and on the object as a wrench the controller adds
  to u before its internal-force QP; or ``"stand_in"``, the object-level PID
  ``systems.mounted_hand.ObjectPDStandIn`` through the same torque map. :func:`run_arm_hand`
  runs every controller of ``ArmHandParams.controllers``.
* The hand plane starts level (gravity normal to it, A.3) and the task keeps the gripper's
  orientation.

The object-level model of the paper assumes a fixed hand base. Here the base accelerates at up to
~1 g; without the compensation the inertial loads on the fingers and the object are unmodelled
and the paper's controller loses the object (``base_compensation = "none"``). :func:`run_arm_hand`
measures what the moving base costs by running the same hand task with the arm still.

The rooms: ``params.py`` (the scenario's params), ``diagram.py`` (the plant and the diagram,
``simulate_arm_hand``), this module (metrics, ``run_arm_hand``), ``figures.py``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from robust_dexterity.models import baxter
from robust_dexterity.models.hand import HandGeometry
from robust_dexterity.sims.arm_hand.diagram import (
    ArmHandRun,
    build_arm_hand_diagram,
    simulate_arm_hand,
)
from robust_dexterity.sims.arm_hand.figures import plot_joint_bounds, plot_object
from robust_dexterity.sims.arm_hand.params import (
    BASE_COMPENSATIONS,
    HAND_CONTROLLERS,
    HAND_GAINS,
    ArmHandParams,
    ArmMotionParams,
    HandTaskParams,
)
from robust_dexterity.sims.common import OMIT_IF_NONE, save_replay
from robust_dexterity.sims.hand.gains import controller_gain
from robust_dexterity.sims.parallel import run_tasks
from robust_dexterity.synthesis.viability import limit_excess
from robust_dexterity.systems.contact_monitor import FIELDS_PER_CONTACT

# Re-exported: the scenario's params belong to its study (the demo and the CLI import them here).
__all__ = [
    "BASE_COMPENSATIONS",
    "HAND_CONTROLLERS",
    "HAND_GAINS",
    "ArmHandParams",
    "ArmMotionParams",
    "HandTaskParams",
]

# Contact counts as "kept" while both fingertips touch; the first instants settle the squeeze.
SETTLE_TIME = 0.05  # s
# A contact force with |f_t| >= SLIDING_RATIO mu f_n counts as sliding (Coulomb: at the edge).
SLIDING_RATIO = 0.99


# ------------------------------------------------------------------------------------------------
# The typed result (its JSON, sims.common.to_jsonable, is the arm_hand.json of before)
# ------------------------------------------------------------------------------------------------


@dataclass
class ArmMetrics:
    """The first guarantee: every arm joint inside its position and velocity limits."""

    max_position_violation: float  # rad
    max_velocity_violation: float  # rad/s
    min_position_margin: float  # rad
    max_speed_fraction_of_v_max: float
    joint_closest_to_its_limit: str


@dataclass
class HandMetrics:
    """The second guarantee: object tracking, both contacts kept, forces inside the cones."""

    rms_position_error_mm: float
    max_position_error_mm: float
    final_position_error_mm: float
    rms_rotation_error_deg: float
    final_rotation_error_deg: float
    both_contacts_fraction: float
    max_cone_ratio: float  # |f_t| / (mu f_n); <= 1 inside the cone
    # Samples at which a contact slides (its force on the cone's edge, within 1 %).
    sliding_fraction: float
    max_normal_force: float  # N
    grasp_kept: bool
    rotation_tracked: bool
    simulated_time_s: float


@dataclass
class PalmAcceleration:
    max_in_plane_acceleration: float  # m/s^2
    max_inertial_force_over_weight: float


@dataclass
class RunSummary:
    """One run (a controller, the arm moving or still)."""

    controller: str
    arm_still: bool
    completed: bool
    failure: str | None
    arm: ArmMetrics
    hand: HandMetrics
    palm: PalmAcceleration
    realtime_factor: float
    wall_time_s: float


@dataclass
class FixedBaseCost:
    """What the moving base costs a controller against its arm-still run."""

    rms_position_error_increase_mm: float
    rms_rotation_error_increase_deg: float
    max_cone_ratio_increase: float


@dataclass
class ArmHandResult:
    """:func:`run_arm_hand`'s result. The optional entries are left out of the JSON while None."""

    params: dict  # dataclasses.asdict(ArmHandParams) as run
    runs: dict[str, RunSummary] = field(default_factory=dict)
    scenario_gain: str | None = field(
        default=None, metadata=OMIT_IF_NONE
    )  # which gain the scenario controller used
    w_max: dict[str, float] | None = field(
        default=None, metadata=OMIT_IF_NONE
    )  # injected, per arm joint
    w_max_capped_joints: list[str] | None = field(default=None, metadata=OMIT_IF_NONE)
    replay: Path | None = field(default=None, metadata=OMIT_IF_NONE)  # with Meshcat
    fixed_base_cost: dict[str, FixedBaseCost] | None = field(
        default=None, metadata=OMIT_IF_NONE
    )  # with the baseline
    figures: list[Path] = field(default_factory=list)


def arm_metrics(run: ArmHandRun) -> ArmMetrics:
    """The first guarantee: every arm joint inside its position and velocity limits."""
    lim = run.handles.limits
    lo, hi, vmax = lim.q_min[:, None], lim.q_max[:, None], lim.v_max[:, None]
    position, velocity = limit_excess(run.q_arm, run.v_arm, lim)  # on the plant's samples
    margin = np.minimum(run.q_arm - lo, hi - run.q_arm)
    return ArmMetrics(
        max_position_violation=float(position.max()),
        max_velocity_violation=float(velocity.max()),
        min_position_margin=float(margin.min()),
        max_speed_fraction_of_v_max=float((np.abs(run.v_arm) / vmax).max()),
        joint_closest_to_its_limit=baxter.ARM_JOINT_NAMES[int(np.argmin(margin.min(axis=1)))],
    )


def hand_metrics(run: ArmHandRun) -> HandMetrics:
    """The second guarantee: object tracking, both contacts kept, forces inside the cones."""
    params = run.handles.params.hand
    mu = HandGeometry().friction
    error = run.x_o - run.reference
    after = run.t >= SETTLE_TIME
    position_error = np.linalg.norm(error[:2], axis=0)
    fn = run.contact[0::FIELDS_PER_CONTACT]  # normal force per fingertip
    ft = run.contact[1::FIELDS_PER_CONTACT]  # tangential magnitude
    touching = fn > 1e-6
    both = touching.all(axis=0)
    ratio = np.where(touching, ft / (mu * np.maximum(fn, 1e-12)), 0.0)
    final_error = float(position_error[-1])
    return HandMetrics(
        rms_position_error_mm=float(1e3 * np.sqrt(np.mean(position_error[after] ** 2))),
        max_position_error_mm=float(1e3 * position_error[after].max()),
        final_position_error_mm=1e3 * final_error,
        rms_rotation_error_deg=float(np.degrees(np.sqrt(np.mean(error[2, after] ** 2)))),
        final_rotation_error_deg=float(np.degrees(error[2, -1])),
        both_contacts_fraction=float(both[after].mean()),
        max_cone_ratio=float(ratio[:, after].max()),  # |f_t| / (mu f_n); <= 1 inside the cone
        # Samples at which a contact slides (its force on the cone's edge, within 1 %).
        sliding_fraction=float((ratio[:, after] >= SLIDING_RATIO).any(axis=0).mean()),
        max_normal_force=float(fn.max()),
        grasp_kept=bool(
            run.failure is None and both[after].all() and final_error < params.tracking_tolerance
        ),
        rotation_tracked=bool(
            run.failure is None and abs(math.degrees(error[2, -1])) < params.rotation_tolerance_deg
        ),
        simulated_time_s=float(run.t[-1]),
    )


def palm_acceleration(run: ArmHandRun, stride: int = 5) -> PalmAcceleration:
    """The hand base's acceleration in the hand plane (finite differences of the palm origin's
    world velocity): what the fixed-base object-level model leaves out, as a force on the object
    relative to its weight."""
    plant = run.handles.plant
    context = plant.CreateDefaultContext()
    palm = run.handles.palm
    bax = run.handles.baxter
    t = run.t[::stride]
    velocities, rotations = [], []
    for k in range(0, run.t.size, stride):
        plant.SetPositions(context, bax.model_instance, run.q_arm[:, k])
        plant.SetVelocities(context, bax.model_instance, run.v_arm[:, k])
        velocities.append(palm.CalcSpatialVelocityInWorld(context).translational())
        rotations.append(palm.CalcPoseInWorld(context).rotation().matrix())
    v = np.array(velocities)
    if len(t) < 3:
        return PalmAcceleration(max_in_plane_acceleration=0.0, max_inertial_force_over_weight=0.0)
    a_world = np.gradient(v, t, axis=0)
    a_hand = np.einsum("kji,kj->ki", np.array(rotations), a_world)  # R^T a
    in_plane = np.linalg.norm(a_hand[:, :2], axis=1)
    return PalmAcceleration(
        max_in_plane_acceleration=float(in_plane.max()),
        max_inertial_force_over_weight=float(in_plane.max() / 9.81),
    )


def _run_label(controller: str, still: bool) -> str:
    return f"{controller}, arm {'still' if still else 'moving'}"


def resolve_gain(params: ArmHandParams, gain_dir: Path) -> tuple[ArmHandParams, str]:
    """``params`` with a gain the scenario controller can load, and a note saying which: the
    configured one, or the nominal gain (labelled as such) when the synthesis cannot provide it."""
    return _resolve_gain(params, gain_dir)[:2]


def _resolve_gain(params: ArmHandParams, gain_dir: Path):
    """:func:`resolve_gain`, and the gain it loaded (``controller_gain``'s ``(L_c, description)``
    for the returned params), so the runs' diagrams do not load and check it again."""
    hand = params.hand
    if hand.gain == "nominal":
        return params, "nominal (sims.hand_closed_loop.nominal_gain)", controller_gain("nominal")

    try:
        gain = controller_gain(hand.gain, gain_dir)
    except (RuntimeError, ValueError) as err:
        note = f"nominal: the synthesized gain '{hand.gain}' is not available ({err})"
        params = dataclasses.replace(params, hand=dataclasses.replace(hand, gain="nominal"))
        return params, note, controller_gain("nominal")
    return params, f"{hand.gain} (synthesized, cached under {Path(gain_dir) / 'gains'})", gain


def run_summary(run: ArmHandRun, controller: str, still: bool) -> RunSummary:
    """The metrics of one run (needs the run's handles)."""
    return RunSummary(
        controller=controller,
        arm_still=still,
        completed=run.failure is None,
        failure=run.failure,
        arm=arm_metrics(run),
        hand=hand_metrics(run),
        palm=palm_acceleration(run),
        realtime_factor=run.realtime_factor,
        wall_time_s=run.wall_time,
    )


def _case(params: ArmHandParams, controller: str) -> ArmHandParams:
    return dataclasses.replace(params, hand=dataclasses.replace(params.hand, controller=controller))


def _simulated_case(task) -> tuple[ArmHandRun, RunSummary]:
    """One run without Meshcat and its metrics, the run detached from its diagram (top level so
    that pool workers can run it; ``task``: params, arm still, gain folder, loaded gain)."""
    params, still, gain_dir, gain = task
    diagram, handles = build_arm_hand_diagram(
        params, None, arm_still=still, gain_dir=gain_dir, gain=gain
    )
    run = simulate_arm_hand(diagram, handles, params.duration)
    return run.detached(), run_summary(run, params.hand.controller, still)


def run_arm_hand(
    params: ArmHandParams | None = None,
    out_dir: Path = Path("out"),
    meshcat=None,
    *,
    baseline: bool = True,
    progress: bool = True,
    gain_dir: Path = Path("out"),
    workers: int | None = None,
) -> ArmHandResult:
    """For each of ``params.controllers``: the moving-arm run and, with ``baseline``, the same hand
    task with the arm still. The first controller's moving run is shown in Meshcat when given.
    Metrics, figures and the replay path. ``gain_dir``: where the synthesized gains are cached
    (``<gain_dir>/gains``), for the scenario controller. A run in which a controller raises (the
    internal-force QP finds no squeeze, say) is kept up to that instant and reported as failed.
    The runs after the first go to ``workers`` processes (default: one per core; 1: here)."""
    params = params or ArmHandParams()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    result = ArmHandResult(params=dataclasses.asdict(params))
    gain = None
    if "scenario" in params.controllers:
        params, result.scenario_gain, gain = _resolve_gain(params, gain_dir)
    cases = [(c, s) for c in params.controllers for s in ((False, True) if baseline else (False,))]
    if meshcat is not None:
        # Baxter's left side and the hand, from the front-left (the view a previous scene set is
        # replaced).
        meshcat.SetCameraPose(camera_in_world=[1.5, 1.6, 0.45], target_in_world=[0.7, 0.85, -0.1])
    # The first case (the first controller, arm moving) runs here, drawn into the Meshcat and
    # giving the figures the diagram's limits; the others on worker processes meanwhile.
    first = {}

    def first_case():
        diagram, handles = build_arm_hand_diagram(
            _case(params, cases[0][0]), meshcat, gain_dir=gain_dir, gain=gain
        )
        first["run"] = simulate_arm_hand(diagram, handles, params.duration)
        first["summary"] = run_summary(first["run"], *cases[0])
        result.w_max = dict(zip(baxter.ARM_JOINT_NAMES, handles.w_max, strict=True))
        result.w_max_capped_joints = handles.capped_joints
        if meshcat is not None:
            result.replay = save_replay(meshcat, out_dir / "arm_hand_replay.html")

    others, _ = run_tasks(
        _simulated_case,
        [(_case(params, c), still, gain_dir, gain) for c, still in cases[1:]],
        workers=workers,
        progress="arm-hand" if progress else None,
        alongside=first_case,
    )
    runs: dict[str, ArmHandRun] = {}
    for (controller, still), (run, summary) in zip(
        cases, [(first["run"], first["summary"]), *others], strict=True
    ):
        runs[_run_label(controller, still)] = run
        result.runs[_run_label(controller, still)] = summary
    if baseline:
        result.fixed_base_cost = {}
        for controller in params.controllers:
            moving = result.runs[_run_label(controller, False)].hand
            still = result.runs[_run_label(controller, True)].hand
            result.fixed_base_cost[controller] = FixedBaseCost(
                rms_position_error_increase_mm=moving.rms_position_error_mm
                - still.rms_position_error_mm,
                rms_rotation_error_increase_deg=moving.rms_rotation_error_deg
                - still.rms_rotation_error_deg,
                max_cone_ratio_increase=moving.max_cone_ratio - still.max_cone_ratio,
            )
    result.figures = [
        plot_joint_bounds(first["run"], out_dir / "arm_hand_joint_bounds.png"),
        plot_object(runs, out_dir / "arm_hand_object.png"),
    ]
    return result


def format_summary(result: ArmHandResult) -> str:
    lines = [
        "Baxter carrying the hand (robust viability QP on the arm; hand controllers: "
        + ", ".join(result.params["controllers"])
        + (f"; scenario gain: {result.scenario_gain}" if result.scenario_gain is not None else "")
        + ")"
    ]
    for name, entry in result.runs.items():
        a, h, p = entry.arm, entry.hand, entry.palm
        lines.append(
            f"  {name}: arm max pos viol {a.max_position_violation:.2e} rad, max vel viol "
            f"{a.max_velocity_violation:.2e} rad/s, closest margin {a.min_position_margin:.3f}"
            f" rad ({a.joint_closest_to_its_limit}), max |v|/v_max "
            f"{a.max_speed_fraction_of_v_max:.2f}"
        )
        lines.append(
            f"    hand: RMS err {h.rms_position_error_mm:.2f} mm / "
            f"{h.rms_rotation_error_deg:.2f} deg, final {h.final_position_error_mm:.2f} mm, "
            f"both contacts {100 * h.both_contacts_fraction:.1f} %, max |f_t|/(mu f_n) "
            f"{h.max_cone_ratio:.2f} (sliding at {100 * h.sliding_fraction:.2f} % of the "
            f"samples), grasp kept: {h.grasp_kept}, rotation tracked: "
            f"{h.rotation_tracked}; palm in-plane accel. "
            f"{p.max_in_plane_acceleration:.2f} m/s^2; real-time factor "
            f"{entry.realtime_factor:.2f}"
        )
        if entry.failure:
            lines.append(f"    STOPPED: {entry.failure}")
    for controller, c in (result.fixed_base_cost or {}).items():
        lines.append(
            f"  {controller}: the moving base costs {c.rms_position_error_increase_mm:+.2f} mm "
            f"RMS, {c.rms_rotation_error_increase_deg:+.2f} deg RMS, cone ratio "
            f"{c.max_cone_ratio_increase:+.2f}"
        )
    return "\n".join(lines)
