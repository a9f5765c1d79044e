"""Closed-loop in-hand manipulation (paper Sec. IV-D): the hand-object contact simulation under the
object-level state feedback of ``systems.object_controller``.

The plant is Drake's MultibodyPlant of ``models.hand`` (two 2-link fingers welded to the world, the
object on a planar joint), discrete with time step 1 ms and the SAP contact solver, point contact
(fingertip spheres on the object's box) with Coulomb friction mu = ``HandGeometry.friction``:

* discrete SAP: convex, stable at 1 ms with stiff contact and stiction, and about 10x faster than
  real time on a planar gripper here, where a continuous plant with contact was unusably slow;
* point contact rather than hydroelastic: the contacts are sphere-on-face, a single point each, which
  is what the paper's grasp map (eq. 30) models; the point-contact stiffness is set explicitly
  (``ClosedLoopConfig.contact``, a ``models.hand.ContactMaterial`` written into the SDF proximity
  properties) so the penetration at the squeeze is ~0.1 mm.

The plant is Drake's ``MultibodyPlantConfig`` (``ClosedLoopConfig.plant``, applied by
``AddMultibodyPlant``) and the simulator Drake's ``SimulatorConfig`` (``ClosedLoopConfig.simulator``,
applied by ``ApplySimulatorConfig``; the diagram has no continuous state, so its integrator only
sets the steps between the discrete updates).

The uncertainty delta is physical: the object is placed so that fingertip 2 touches it at
(-r0, -delta) in the object frame (the fingers start at q0 = IK(x_o0, delta), the object at x_o0),
while the controller keeps G_hat = G(0) and so estimates a pose off by about (0, delta/2, delta/(2 r0 +
2 rho)). For delta = 0, IK(x_o0, 0) is the paper's q0 (IC1: q_eq; IC2: q_0^2) to 1e-4 rad.

The reference is the paper's move (40 mm along x with a rotation of about 11 degrees; the sign is not
printed, we use the direction the fingers reach best, +x with -11 deg: ``MOVE``) as a minimum-jerk
ramp from the initial pose, output with its derivative ([r; r_dot], 6).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import MeshcatVisualizer
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import MatrixGain, Multiplexer, TrajectorySource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial
from robust_dexterity.models.checks import check_positive
from robust_dexterity.models.hand import (
    PAPER_MOVE,
    Q_EQ,
    Q_IC2,
    XO_EQ,
    XO_IC2,
    ContactMaterial,
    HandGeometry,
    add_hand_and_object,
    hand_actuation_routing,
    set_hand_state,
)
from robust_dexterity.synthesis.grasp import check_delta
from robust_dexterity.synthesis.hand_dynamics import inverse_kinematics
from robust_dexterity.systems.contact_monitor import FIELDS_PER_CONTACT, FingertipContactMonitor
from robust_dexterity.systems.contact_overlay import ContactForceOverlay
from robust_dexterity.systems.object_controller import ObjectControllerParams, ObjectStateFeedback

# Paper Sec. IV-D: initial conditions (q0 rad, x_o0 m, m, rad), zero velocities.
INITIAL_CONDITIONS = {1: (Q_EQ, XO_EQ), 2: (Q_IC2, XO_IC2)}
# The move of Sec. IV: 40 mm along x and about 11 deg (sign ours, see the module docstring).
MOVE = PAPER_MOVE.copy()
CONTROLLERS = ("delta", "feas", "opt")


def _default_plant_config() -> MultibodyPlantConfig:
    """Discrete SAP at 1 ms with point contact (the module docstring says why)."""
    return MultibodyPlantConfig(
        time_step=1e-3, discrete_contact_approximation="sap", contact_model="point"
    )


def _default_simulator_config() -> SimulatorConfig:
    """What a default ``Simulator`` uses (read back with ``ExtractSimulatorConfig``): RK3,
    error-controlled, no realtime pacing."""
    return SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=0.1, accuracy=1e-4)


@dataclass(frozen=True)
class ClosedLoopConfig:
    """One closed-loop run (SI units)."""

    ic: int = 1
    delta: float = 0.0  # m, true contact-2 offset (the controller assumes 0)
    duration: float = 6.0  # s
    move: np.ndarray = field(default_factory=lambda: MOVE.copy())
    move_start: float = 0.5  # s
    move_duration: float = 2.0  # s, minimum-jerk ramp
    plant: MultibodyPlantConfig = field(default_factory=_default_plant_config)
    simulator: SimulatorConfig = field(default_factory=_default_simulator_config)
    # Point contact 1e4 N/m (1 N squeeze -> 0.1 mm), SAP relaxation time 0.05 s.
    contact: ContactMaterial = field(default_factory=ContactMaterial)
    initial_pose: np.ndarray | None = None  # overrides the IC's x_o0 (Monte Carlo)
    log_period: float = 1e-3  # s
    geometry: HandGeometry = field(default_factory=HandGeometry)

    def __post_init__(self):
        if self.ic not in INITIAL_CONDITIONS:
            raise ValueError(f"ic={self.ic!r}; valid initial conditions: 1, 2 (paper Sec. IV-D)")
        check_delta(self.delta)
        for name in ("duration", "move_duration", "log_period"):
            check_positive(f"ClosedLoopConfig.{name}", getattr(self, name), "s")
        # The fingertip contact needs SAP's discrete solver; a continuous plant is unusably slow.
        check_positive("ClosedLoopConfig.plant.time_step", self.plant.time_step, "s")
        check_positive("ClosedLoopConfig.move_start", self.move_start, "s", allow_zero=True)
        move = np.asarray(self.move, dtype=float)
        if move.shape != (3,) or not np.isfinite(move).all():
            raise ValueError(f"move={self.move!r} must be 3 finite numbers (m, m, rad)")
        object.__setattr__(self, "move", move)
        if self.initial_pose is not None:
            pose = np.asarray(self.initial_pose, dtype=float)
            if pose.shape != (3,) or not np.isfinite(pose).all():
                raise ValueError(f"initial_pose={self.initial_pose!r} must be 3 finite numbers")
            object.__setattr__(self, "initial_pose", pose)

    @property
    def x_o0(self) -> np.ndarray:
        return INITIAL_CONDITIONS[self.ic][1] if self.initial_pose is None else self.initial_pose

    @property
    def q0(self) -> np.ndarray:
        """Joint angles grasping the true object (contact 2 at -delta) at x_o0."""
        return inverse_kinematics(self.x_o0, self.delta, self.geometry)

    @property
    def move_end(self) -> float:
        return self.move_start + self.move_duration


def reference_trajectory(config: ClosedLoopConfig, n_knots: int = 41) -> PiecewisePolynomial:
    """Minimum-jerk ramp x_o0 -> x_o0 + move over [move_start, move_end], constant outside."""
    s = np.linspace(0.0, 1.0, n_knots)
    shape = 10 * s**3 - 15 * s**4 + 6 * s**5
    rate = (30 * s**2 - 60 * s**3 + 30 * s**4) / config.move_duration
    times = config.move_start + s * config.move_duration
    values = config.x_o0[:, None] + config.move[:, None] * shape[None]
    rates = config.move[:, None] * rate[None]
    if config.move_start > 0:
        times = np.concatenate([[0.0], times])
        values = np.column_stack([config.x_o0, values])
        rates = np.column_stack([np.zeros(3), rates])
    return PiecewisePolynomial.CubicHermite(times, values, rates)


@dataclass
class ClosedLoopHandles:
    """What a caller of :func:`build_closed_loop` needs."""

    plant: object
    scene_graph: object
    hand: object  # models.hand.HandHandles
    controller: ObjectStateFeedback
    reference: object
    # Every logged signal in one sink, side by side: "state" (the plant's), "torque", "estimate",
    # "reference", "contact", and with a fault hook (sims.hand.faults) "sensed_state" (what the
    # controller read) and "applied_torque" (what the plant received).
    log: VectorLogSink
    log_columns: dict[str, slice]
    visualizer: object | None
    overlay: ContactForceOverlay | None = None  # with Meshcat: forces and friction cones

    def logged(self, name: str, context) -> tuple[np.ndarray, np.ndarray]:
        """(sample times, rows of samples) of the logged signal ``name`` after a run."""
        log = self.log.FindLog(context)
        return log.sample_times(), log.data()[self.log_columns[name]].T


def add_hand_plant(builder, config: ClosedLoopConfig):
    """The hand-object plant of ``config`` (Drake's config, the contact material in the model),
    finalized, and ``hand_state``: a MatrixGain picking [q1..q4, v1..v4] out of its state.
    Returns (plant, scene_graph, hand handles, hand_state)."""
    plant, scene_graph = AddMultibodyPlant(config.plant, builder)
    hand = add_hand_and_object(plant, config.geometry, material=config.contact)
    plant.Finalize()

    # hand_state = [q1..q4, v1..v4] picked out of the plant state.
    nq, nv = plant.num_positions(), plant.num_velocities()
    select = np.zeros((8, nq + nv))
    for k, joint in enumerate(hand.finger_joints):
        select[k, joint.position_start()] = 1.0
        select[4 + k, nq + joint.velocity_start()] = 1.0
    hand_state = builder.AddNamedSystem("hand_state", MatrixGain(select))
    builder.Connect(plant.get_state_output_port(), hand_state.get_input_port())
    return plant, scene_graph, hand, hand_state


def build_closed_loop(
    config: ClosedLoopConfig,
    params: ObjectControllerParams,
    meshcat=None,
    *,
    reference_law: bool = False,
    sensor_fault=None,
    actuator_fault=None,
) -> tuple[object, ClosedLoopHandles]:
    """The diagram: plant + scene graph, controller, reference, contact monitor, logs, Meshcat.
    ``reference_law`` runs the controller's slow reference law (``ObjectStateFeedback``).

    ``sensor_fault`` / ``actuator_fault`` (optional, ``sims.hand.faults``): ``(builder, port) ->
    port`` adding systems between the measured hand state [q, v] (8) and the controller, or between
    the controller's joint torque (4) and the plant; both ends are then logged."""
    builder = DiagramBuilder()
    plant, scene_graph, hand, hand_state = add_hand_plant(builder, config)

    controller = builder.AddNamedSystem(
        "controller", ObjectStateFeedback(params, reference_law=reference_law)
    )
    reference = builder.AddNamedSystem(
        "reference",
        TrajectorySource(reference_trajectory(config), output_derivative_order=1),
    )
    sensed = hand_state.get_output_port()
    if sensor_fault is not None:
        sensed = sensor_fault(builder, sensed)
    builder.Connect(sensed, controller.GetInputPort("hand_state"))
    if params.reference_size == 6:
        builder.Connect(reference.get_output_port(), controller.GetInputPort("reference"))
    else:
        pose_only = builder.AddSystem(MatrixGain(np.eye(3, 6)))
        builder.Connect(reference.get_output_port(), pose_only.get_input_port())
        builder.Connect(pose_only.get_output_port(), controller.GetInputPort("reference"))
    if params.use_object_sensor:
        start_q, start_v = hand.object_joint.position_start(), hand.object_joint.velocity_start()
        nq = plant.num_positions()
        pick = np.zeros((6, nq + plant.num_velocities()))
        pick[0:3, start_q : start_q + 3] = np.eye(3)
        pick[3:6, nq + start_v : nq + start_v + 3] = np.eye(3)
        sensor = builder.AddNamedSystem("object_sensor", MatrixGain(pick))
        builder.Connect(plant.get_state_output_port(), sensor.get_input_port())
        builder.Connect(sensor.get_output_port(), controller.GetInputPort("object_state"))
    actuation = builder.AddNamedSystem("actuation", MatrixGain(hand_actuation_routing(plant, hand)))
    applied = controller.GetOutputPort("joint_torque")
    if actuator_fault is not None:
        applied = actuator_fault(builder, applied)
    builder.Connect(applied, actuation.get_input_port())
    builder.Connect(actuation.get_output_port(), plant.get_actuation_input_port())

    monitor = builder.AddNamedSystem(
        "contact_monitor", FingertipContactMonitor(hand.fingertip_bodies, hand.object_body)
    )
    builder.Connect(plant.get_contact_results_output_port(), monitor.get_input_port())

    logged = {
        "state": plant.get_state_output_port(),
        "torque": controller.GetOutputPort("joint_torque"),
        "estimate": controller.GetOutputPort("object_estimate"),
        "reference": reference.get_output_port(),
        "contact": monitor.get_output_port(),
    }
    if sensor_fault is not None:
        logged["sensed_state"] = sensed
    if actuator_fault is not None:
        logged["applied_torque"] = applied
    # One sink behind a Multiplexer: every sink is a periodic event of its own, and at 1 kHz five
    # of them cost about a tenth of the loop.
    signals = builder.AddNamedSystem("logged", Multiplexer([p.size() for p in logged.values()]))
    columns, start = {}, 0
    for i, (name, port) in enumerate(logged.items()):
        builder.Connect(port, signals.get_input_port(i))
        columns[name], start = slice(start, start + port.size()), start + port.size()
    log = builder.AddNamedSystem("log", VectorLogSink(start, config.log_period))
    builder.Connect(signals.get_output_port(), log.get_input_port())
    handles = ClosedLoopHandles(
        plant=plant,
        scene_graph=scene_graph,
        hand=hand,
        controller=controller,
        reference=reference,
        log=log,
        log_columns=columns,
        visualizer=None,
    )
    if meshcat is not None:
        handles.visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
        # Forces and friction cones, drawn live and into the replay (run_closed_loop records).
        handles.overlay = builder.AddNamedSystem(
            "contact_overlay",
            ContactForceOverlay(
                meshcat, hand.fingertip_bodies, hand.object_body, config.geometry.friction
            ),
        )
        builder.Connect(plant.get_contact_results_output_port(), handles.overlay.get_input_port())
    return builder.Build(), handles


# ---- running and measuring -------------------------------------------------------------------

# Success thresholds of a run (Monte Carlo and tests).
CONTACT_LOST_FORCE = 1e-3  # N: below this normal force a contact counts as open
CONTACT_LOST_TIME = 0.02  # s: a contact open longer than this loses the grasp
SLIP_TOLERANCE = 0.002  # m of accumulated sliding per contact
RMS_TOLERANCE = 0.005  # m, RMS position tracking error
RMS_ANGLE_TOLERANCE = math.radians(5.0)  # rad, RMS angle tracking error
SETTLE_POSITION = 0.001  # m, settling band on the position error
SETTLE_ANGLE = math.radians(1.0)  # rad, settling band on the angle error
DIVERGED_DISTANCE = 0.05  # m from the reference: the object has left the hand


@dataclass
class ClosedLoopResult:
    """Logs (rows are samples) and metrics of one run."""

    config: ClosedLoopConfig
    times: np.ndarray
    object_pose: np.ndarray  # (n, 3) true pose
    object_velocity: np.ndarray  # (n, 3)
    joint_angles: np.ndarray  # (n, 4)
    reference: np.ndarray  # (n, 6) [r; r_dot]
    estimate: np.ndarray  # (n, 6) the controller's object state
    torque: np.ndarray  # (n, 4)
    contact: np.ndarray  # (n, 2, 4) per finger: f_n, f_t, slip speed, in contact
    metrics: dict
    wall_time: float
    sensed_state: np.ndarray | None = None  # (n, 8) with a sensor fault: the controller's input
    applied_torque: np.ndarray | None = None  # (n, 4) with an actuator fault: the plant's input


def run_closed_loop(
    config: ClosedLoopConfig,
    params: ObjectControllerParams,
    meshcat=None,
    *,
    reference_law: bool = False,
    sensor_fault=None,
    actuator_fault=None,
) -> ClosedLoopResult:
    """Builds, initializes (IC, zero velocities) and simulates one run; computes its metrics.

    A run whose simulation fails (the solver diverges after the grasp is lost) ends early and is
    reported with ``metrics["completed"] = False`` rather than raising."""

    diagram, h = build_closed_loop(
        config,
        params,
        meshcat,
        reference_law=reference_law,
        sensor_fault=sensor_fault,
        actuator_fault=actuator_fault,
    )
    context = diagram.CreateDefaultContext()
    plant_context = h.plant.GetMyMutableContextFromRoot(context)

    set_hand_state(h.plant, plant_context, h.hand, config.q0, config.x_o0)
    simulator = Simulator(diagram, context)
    ApplySimulatorConfig(config.simulator, simulator)
    if h.visualizer is not None:
        h.visualizer.StartRecording()
        h.overlay.record_into(h.visualizer.get_mutable_recording())
    start = time.perf_counter()
    completed, failure = True, None
    try:
        simulator.Initialize()
        # Advance in chunks so a lost object stops the run instead of integrating garbage.
        t = 0.0
        while t < config.duration - 1e-12:
            t = min(config.duration, t + 0.25)
            simulator.AdvanceTo(t)
            pose = h.hand.object_joint.get_translation(plant_context)
            ref = h.reference.get_output_port().Eval(h.reference.GetMyContextFromRoot(context))
            if not np.isfinite(pose).all() or np.linalg.norm(pose - ref[:2]) > DIVERGED_DISTANCE:
                completed, failure = False, f"object left the hand at t = {t:.2f} s"
                break
    except RuntimeError as err:
        completed, failure = False, f"simulation failed at t = {context.get_time():.3f} s: {err}"
    wall = time.perf_counter() - start
    if h.visualizer is not None:
        h.visualizer.StopRecording()
        h.overlay.stop_recording()
        h.visualizer.PublishRecording()

    times, state = h.logged("state", context)
    nq = h.plant.num_positions()
    oq, ov = h.hand.object_joint.position_start(), h.hand.object_joint.velocity_start()
    fq = [j.position_start() for j in h.hand.finger_joints]
    torque, estimate, reference, contact = (
        h.logged(name, context)[1] for name in ("torque", "estimate", "reference", "contact")
    )
    result = ClosedLoopResult(
        config=config,
        times=times,
        object_pose=state[:, oq : oq + 3],
        object_velocity=state[:, nq + ov : nq + ov + 3],
        joint_angles=state[:, fq],
        reference=reference,
        estimate=estimate,
        torque=torque,
        contact=contact.reshape(len(times), 2, FIELDS_PER_CONTACT),
        metrics={},
        wall_time=wall,
    )
    if "sensed_state" in h.log_columns:
        result.sensed_state = h.logged("sensed_state", context)[1]
    if "applied_torque" in h.log_columns:
        result.applied_torque = h.logged("applied_torque", context)[1]
    result.metrics = compute_metrics(result, params, completed=completed, failure=failure)
    return result


def compute_metrics(result: ClosedLoopResult, params, *, completed=True, failure=None) -> dict:
    """RMS tracking error, final (static) error, settling time, friction-cone ratio and violation,
    contact loss, slip, real-time factor, and the verdicts against the stated thresholds."""
    config = result.config
    t = result.times
    mu = config.geometry.friction
    err = result.object_pose - result.reference[:, :3]
    pos_err = np.linalg.norm(err[:, :2], axis=1)
    ang_err = np.abs(err[:, 2])
    dt = np.diff(t, prepend=t[0]) if len(t) else t
    f_n, f_t = result.contact[:, :, 0], result.contact[:, :, 1]
    slip_speed, touching = result.contact[:, :, 2], result.contact[:, :, 3]
    loaded = f_n > CONTACT_LOST_FORCE
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(loaded, f_t / (mu * f_n), 0.0)
    cone_violation = np.where(loaded, f_t - mu * f_n, 0.0)
    # Longest time each contact carries (almost) no load, after the first 50 ms of squeezing in.
    open_time = []
    for i in range(2):
        longest = run = 0.0
        for k in range(len(t)):
            if t[k] < 0.05:
                continue
            run = run + dt[k] if not loaded[k, i] else 0.0
            longest = max(longest, run)
        open_time.append(longest)
    slip = (slip_speed * touching * dt[:, None]).sum(axis=0)
    outside = (pos_err > SETTLE_POSITION) | (ang_err > SETTLE_ANGLE)
    if not completed:
        settling = math.inf
    elif outside.any():
        last = np.flatnonzero(outside)[-1]
        settling = math.inf if last == len(t) - 1 else max(0.0, t[last + 1] - config.move_end)
    else:
        settling = 0.0
    grasp_kept = completed and max(open_time) <= CONTACT_LOST_TIME
    rms_position = float(np.sqrt(np.mean(pos_err**2))) if len(t) else math.inf
    metrics = {
        "ic": config.ic,
        "delta_mm": config.delta * 1e3,
        "completed": completed,
        "failure": failure,
        "simulated_time_s": float(t[-1]) if len(t) else 0.0,
        "rms_position_error_mm": rms_position * 1e3,
        "rms_angle_error_deg": math.degrees(float(np.sqrt(np.mean(ang_err**2))))
        if len(t)
        else math.inf,
        "final_position_error_mm": float(pos_err[-1]) * 1e3 if len(t) else math.inf,
        "final_angle_error_deg": math.degrees(float(ang_err[-1])) if len(t) else math.inf,
        "final_error_xy_theta": err[-1].tolist() if len(t) else None,
        "settling_time_after_move_s": settling,
        "max_cone_ratio": float(ratio.max()) if len(t) else math.nan,
        "max_cone_violation_N": float(max(0.0, cone_violation.max())) if len(t) else math.nan,
        "min_normal_force_N": float(f_n[t >= 0.05].min()) if (t >= 0.05).any() else math.nan,
        "max_normal_force_N": float(f_n.max()) if len(t) else math.nan,
        "longest_contact_loss_s": [float(v) for v in open_time],
        "slip_mm": (slip * 1e3).tolist(),
        "max_torque_Nm": float(np.abs(result.torque).max()) if len(t) else math.nan,
        "grasp_kept": bool(grasp_kept),
        "real_time_factor": (float(t[-1]) / result.wall_time)
        if len(t) and result.wall_time
        else 0.0,
    }
    rms_angle = float(np.sqrt(np.mean(ang_err**2))) if len(t) else math.inf
    metrics["success"] = bool(
        grasp_kept
        and max(slip) <= SLIP_TOLERANCE
        and rms_position <= RMS_TOLERANCE
        and rms_angle <= RMS_ANGLE_TOLERANCE
    )
    return metrics
