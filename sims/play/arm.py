"""``rdex play arm``: a robot under the robust viability filter, live in Meshcat, driven by sliders.

The loop is the Cartesian test of thesis Sec. 2.4.2 on the ideal plant (``q'' = a + w`` per joint,
held over the control period ``dt``, the setting in which the robust filter's guarantee is exact):
task-space inverse dynamics (2.56)/(2.57) with the viability bounds as constraints
(``systems.viability_filter.TaskSpaceViabilityQP``) toward an end-effector position set by three
sliders, under the velocity-sign adversary ``w = w_max sign(v)`` with ``w_max = level * a_max``
(capped per joint to what the discrete-time condition (2.28) admits, as ``DisturbanceParams``).

Sliders: target x, y, z (m, world), disturbance level, filter method (0 naive, 1 viability,
2 robust); a button resets the episode. A method or level change replaces the QP's filter
parameters between two simulation steps (:class:`LiveTaskSpaceFilter`, under a lock) without
restarting. A sphere on every joint turns orange when the joint is within ``warning_fraction`` of
its range from a position bound and red when it is past it, so a user sees the naive filter
break a limit (red) where the robust one holds (at most orange).

The robot is a parameter (:class:`PlayRobot`); Baxter's left arm target with all 14 arm joints
controlled is the one defined here.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import (
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Rgba,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import MatrixGain
from pydrake.systems.rendering import MultibodyPositionToGeometryPose
from robust_dexterity.models import baxter
from robust_dexterity.models.checks import check_positive, check_range
from robust_dexterity.sims.viability.arm import DisturbanceParams
from robust_dexterity.synthesis.viability import (
    METHODS,
    JointLimits,
    acceleration_bounds,
    disturbance,
)
from robust_dexterity.systems.acceleration_plant import IdealAccelerationPlant
from robust_dexterity.systems.viability_filter import (
    TaskSpaceQPParams,
    TaskSpaceViabilityQP,
    ViabilityFilterParams,
)

SLIDER_X, SLIDER_Y, SLIDER_Z = "target x (m)", "target y (m)", "target z (m)"
SLIDER_LEVEL = "disturbance level w_max / a_max"
SLIDER_METHOD = "filter: 0 naive, 1 viability, 2 robust"
BUTTON_RESET = "reset episode"
LEVEL_RANGE = (0.0, 0.9)
OK, NEAR, PAST = Rgba(0.2, 0.7, 0.2, 0.9), Rgba(1.0, 0.55, 0.0, 0.95), Rgba(0.9, 0.05, 0.05, 1.0)


@dataclass(frozen=True)
class PlayRobot:
    """What the play loop needs of a robot: its model, limits, initial posture, end effector."""

    name: str
    # (MultibodyPlant, simplified_visuals) -> (joints in velocity order, end-effector frame);
    # simplified visuals keep a recorded replay small.
    add_model: Callable
    limits: JointLimits
    q0: np.ndarray
    target_offset: np.ndarray  # m, initial slider target relative to the initial gripper
    camera: tuple  # (camera position, target) in the world


def baxter_robot(side: str = "left") -> PlayRobot:
    def add_model(plant, simplified_visuals: bool = False):
        handles = baxter.add_baxter(plant, simplified_visuals=simplified_visuals)
        return handles.arm_joints, handles.end_effector_frames[side]

    return PlayRobot(
        name="baxter",
        add_model=add_model,
        limits=JointLimits.from_limits(baxter.baxter_arm_limits()),
        q0=baxter.default_arm_configuration(),
        # The thesis' target lies outside the workspace (1.2, 0.6, 0.4); the start is reachable.
        target_offset=np.array([0.3, 0.2, 0.1]),
        camera=((2.6, 1.8, 1.2), (0.4, 0.2, 0.3)),
    )


ROBOTS = {"baxter": baxter_robot}


@dataclass
class PlayArmParams:
    robot: str = "baxter"
    method: str = "robust"
    level: float = 1.0 / 3.0  # w_max / a_max (thesis Sec. 2.4: 1/3)
    dt: float = 0.01  # s, control period (thesis Cartesian tests)
    duration: float | None = None  # s simulated; None: until Ctrl-C
    realtime_rate: float = 1.0
    poll_period: float = 0.05  # s simulated between two reads of the sliders
    warning_fraction: float = 0.05  # of the joint's range: the orange band inside each bound
    record: bool = False
    # s of simulated time recorded from the start (a replay stays <= 10 MB: docs/play.md)
    record_seconds: float = 12.0

    def __post_init__(self) -> None:
        check_positive("record_seconds", self.record_seconds, "s")
        if self.robot not in ROBOTS:
            raise ValueError(f"robot={self.robot!r}; valid: {', '.join(ROBOTS)}")
        if self.method not in METHODS:
            raise ValueError(f"method={self.method!r}; valid: {', '.join(METHODS)}")
        check_range("level", self.level, *LEVEL_RANGE)
        if self.duration is not None:
            check_positive("duration", self.duration, "s", hint="or None: until Ctrl-C")
        for name in ("dt", "poll_period", "warning_fraction"):
            check_positive(name, getattr(self, name))
        check_positive("realtime_rate", self.realtime_rate, allow_zero=True)
        ratio = self.poll_period / self.dt
        if not math.isclose(ratio, round(ratio), rel_tol=1e-9):
            raise ValueError(f"poll_period={self.poll_period} must be a multiple of dt={self.dt}")


def filter_params(limits: JointLimits, dt: float, method: str, level: float):
    """(ViabilityFilterParams, w_max) for a disturbance level, capped per joint as in the studies."""
    w_max, _ = DisturbanceParams(kind="sign", ratio=level).w_max(limits, dt)
    return ViabilityFilterParams(limits, dt, w_max, method), w_max


class LiveTaskSpaceFilter(LeafSystem):
    """``TaskSpaceViabilityQP`` whose filter (method, w_max) can change while a simulation runs.

    Inputs ``state`` (2n), ``target_position`` (3, world; the orientation stays the initial one).
    Outputs ``acceleration`` (n) and ``bounds`` (2n), held over ``dt``. :meth:`set_filter` builds
    the new QP first and swaps it under a lock. ``max_excess`` (n) is the largest position excess
    past a bound seen at the control instants since the last :meth:`reset_excess`."""

    def __init__(self, plant, ee_frame, qp_params: TaskSpaceQPParams, orientation):
        super().__init__()
        self._plant, self._frame, self._orientation = plant, ee_frame, orientation
        self._lock = threading.Lock()
        self._qp_params = qp_params
        self._qp = TaskSpaceViabilityQP(plant, ee_frame, qp_params)
        n = qp_params.filter.n_joints
        self._n = n
        self.max_excess = np.zeros(n)
        self._state = self.DeclareVectorInputPort("state", 2 * n)
        self._target = self.DeclareVectorInputPort("target_position", 3)
        self._command = self.DeclareDiscreteState(n)
        self._bounds = self.DeclareDiscreteState(2 * n)
        self.DeclarePeriodicDiscreteUpdateEvent(qp_params.filter.dt, 0.0, self._update)
        self.DeclareStateOutputPort("acceleration", self._command)
        self.DeclareStateOutputPort("bounds", self._bounds)

    @property
    def filter(self) -> ViabilityFilterParams:
        return self._qp_params.filter

    def set_filter(self, params: ViabilityFilterParams) -> None:
        qp_params = TaskSpaceQPParams(
            filter=params,
            kp=self._qp_params.kp,
            kd=self._qp_params.kd,
            postural_weight=self._qp_params.postural_weight,
            q_posture=self._qp_params.q_posture,
        )
        qp = TaskSpaceViabilityQP(self._plant, self._frame, qp_params)
        with self._lock:
            self._qp, self._qp_params = qp, qp_params

    def bounds(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        """The installed filter's bounds at (q, v)."""
        f = self.filter
        return acceleration_bounds(q, v, f.limits, f.dt, f.w_max, f.method, check_condition=False)

    def reset_excess(self) -> None:
        self.max_excess = np.zeros(self._n)

    def _update(self, context, discrete_state) -> None:
        x = self._state.Eval(context)
        q, v = x[: self._n], x[self._n :]
        target = RigidTransform(self._orientation, self._target.Eval(context))
        with self._lock:
            lim = self._qp_params.filter.limits
            self.max_excess = np.maximum(
                self.max_excess, np.maximum(np.maximum(q - lim.q_max, lim.q_min - q), 0.0)
            )
            qdd, lb, ub, _, _ = self._qp.solve(q, v, target)
        discrete_state.get_mutable_vector(self._command).SetFromVector(qdd)
        discrete_state.get_mutable_vector(self._bounds).SetFromVector(np.concatenate([lb, ub]))


class LiveDisturbance(LeafSystem):
    """The velocity-sign adversary ``w = w_max sign(v)`` held over ``dt``; ``w_max`` settable."""

    def __init__(self, n: int, dt: float, w_max):
        super().__init__()
        self.w_max = np.asarray(w_max, dtype=float)
        self._n = n
        self._state = self.DeclareVectorInputPort("state", 2 * n)
        w = self.DeclareDiscreteState(n)
        self.DeclarePeriodicDiscreteUpdateEvent(dt, 0.0, self._update)
        self.DeclareStateOutputPort("disturbance", w)

    def _update(self, context, discrete_state) -> None:
        v = self._state.Eval(context)[self._n :]
        discrete_state.set_value(0, disturbance("sign", self.w_max, v))


class SliderTarget(LeafSystem):
    """The target-position sliders as a vector output (3, world m)."""

    def __init__(self, meshcat):
        super().__init__()
        self._meshcat = meshcat
        self.DeclareVectorOutputPort("target_position", 3, self._calc)

    def read(self) -> np.ndarray:
        return np.array([self._meshcat.GetSliderValue(s) for s in (SLIDER_X, SLIDER_Y, SLIDER_Z)])

    def _calc(self, context, output) -> None:
        output.SetFromVector(self.read())


@dataclass
class PlayArmHandles:
    robot: PlayRobot
    plant: MultibodyPlant  # kinematic model: visuals and the QP's kinematics
    joints: tuple
    ideal_plant: IdealAccelerationPlant
    controller: LiveTaskSpaceFilter
    disturbance: LiveDisturbance
    visualizer: MeshcatVisualizer
    ee_frame: object  # the end-effector Frame of ``plant``
    ee_start: RigidTransform


def build_play_arm(params: PlayArmParams, meshcat) -> tuple[object, PlayArmHandles]:
    """Ideal plant -> positions -> SceneGraph -> Meshcat; live filter QP and disturbance."""
    robot = ROBOTS[params.robot]()
    n = robot.limits.n_joints
    builder = DiagramBuilder()
    scene_graph = builder.AddSystem(SceneGraph())
    plant = MultibodyPlant(time_step=0.0)  # kinematics only: never simulated
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    joints, ee_frame = robot.add_model(plant, params.record)
    if plant.num_positions() != n:
        raise ValueError(f"{robot.name}: {plant.num_positions()} positions but {n} joint limits")
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, robot.q0)
    ee_start = ee_frame.CalcPoseInWorld(context)

    ideal = builder.AddNamedSystem("ideal_plant", IdealAccelerationPlant(n, q0=robot.q0))
    fparams, w_max = filter_params(robot.limits, params.dt, params.method, params.level)
    qp_params = TaskSpaceQPParams(filter=fparams, q_posture=robot.q0)
    controller = builder.AddNamedSystem(
        "live_filter", LiveTaskSpaceFilter(plant, ee_frame, qp_params, ee_start.rotation())
    )
    dist = builder.AddNamedSystem("disturbance", LiveDisturbance(n, params.dt, w_max))
    target = builder.AddNamedSystem("slider_target", SliderTarget(meshcat))
    state = ideal.GetOutputPort("state")
    builder.Connect(state, controller.GetInputPort("state"))
    builder.Connect(target.get_output_port(), controller.GetInputPort("target_position"))
    builder.Connect(state, dist.GetInputPort("state"))
    builder.Connect(controller.GetOutputPort("acceleration"), ideal.GetInputPort("acceleration"))
    builder.Connect(dist.GetOutputPort("disturbance"), ideal.GetInputPort("disturbance"))
    positions = builder.AddNamedSystem("positions", MatrixGain(np.eye(n, 2 * n)))
    builder.Connect(state, positions.get_input_port())
    to_pose = builder.AddNamedSystem("to_pose", MultibodyPositionToGeometryPose(plant))
    builder.Connect(positions.get_output_port(), to_pose.get_input_port())
    builder.Connect(
        to_pose.get_output_port(), scene_graph.get_source_pose_port(plant.get_source_id())
    )
    visualizer = MeshcatVisualizer.AddToBuilder(
        builder,
        scene_graph,
        meshcat,
        MeshcatVisualizerParams(delete_on_initialization_event=False, publish_period=1.0 / 30.0),
    )
    handles = PlayArmHandles(
        robot, plant, tuple(joints), ideal, controller, dist, visualizer, ee_frame, ee_start
    )
    return builder.Build(), handles


def probe_state(limits: JointLimits) -> tuple[np.ndarray, np.ndarray]:
    """A fixed state where the bounds are active: 5 % of the range below every upper bound, moving
    toward it at 90 % of the speed that can still stop there. The installed filter's bounds at this
    state show how its method and w_max act, independently of where the arm is."""
    gap = 0.05 * (limits.q_max - limits.q_min)
    v = np.minimum(0.9 * np.sqrt(2.0 * limits.a_max * gap), 0.9 * limits.v_max)
    return limits.q_max - gap, v


def joint_states(q, limits: JointLimits, warning_fraction: float) -> list[str]:
    """Per joint: "ok", "near" (inside the warning band at a bound) or "past" (beyond a bound)."""
    band = warning_fraction * (limits.q_max - limits.q_min)
    states = []
    for i, value in enumerate(q):
        if value > limits.q_max[i] or value < limits.q_min[i]:
            states.append("past")
        elif value > limits.q_max[i] - band[i] or value < limits.q_min[i] + band[i]:
            states.append("near")
        else:
            states.append("ok")
    return states


@dataclass
class PlayArmResult:
    events: list[dict] = field(default_factory=list)
    # t, method, level, q, target (the QP's), ee (position), bounds at probe_state, joint states
    trace: list[dict] = field(default_factory=list)
    max_excess_by_method: dict = field(default_factory=dict)  # rad, at control instants
    simulated_time: float = 0.0
    wall_time: float = 0.0

    @property
    def realtime_factor(self) -> float:
        return self.simulated_time / self.wall_time if self.wall_time > 0 else 0.0


def add_arm_sliders(meshcat, params: PlayArmParams, target) -> None:
    for name, value in zip((SLIDER_X, SLIDER_Y, SLIDER_Z), target, strict=True):
        meshcat.AddSlider(name, value - 1.5, value + 1.5, 0.01, value)
    meshcat.AddSlider(SLIDER_LEVEL, *LEVEL_RANGE, 0.01, params.level)
    meshcat.AddSlider(SLIDER_METHOD, 0, len(METHODS) - 1, 1, METHODS.index(params.method))
    meshcat.AddButton(BUTTON_RESET)


def run_play_arm(
    params: PlayArmParams,
    meshcat,
    *,
    on_poll: Callable[[float, PlayArmResult], None] | None = None,
    stop: Callable[[PlayArmResult], bool] | None = None,
) -> PlayArmResult:
    """A live session until ``params.duration``, ``stop(result)`` or Ctrl-C."""
    meshcat.DeleteAddedControls()
    diagram, h = build_play_arm(params, meshcat)
    robot, limits = h.robot, h.robot.limits
    target0 = h.ee_start.translation() + robot.target_offset
    add_arm_sliders(meshcat, params, target0)
    # The slider rounds the level to its step: start from what it shows.
    level = round(meshcat.GetSliderValue(SLIDER_LEVEL), 6)
    if level != params.level:
        fparams, w_max = filter_params(limits, params.dt, params.method, level)
        h.controller.set_filter(fparams)
        h.disturbance.w_max = w_max
    meshcat.SetCameraPose(*robot.camera)
    simulator = Simulator(diagram)
    ResetIntegratorFromFlags(simulator, "runge_kutta2", params.dt)
    simulator.get_mutable_integrator().set_fixed_step_mode(True)
    simulator.set_target_realtime_rate(params.realtime_rate)
    context = simulator.get_mutable_context()
    ideal_context = h.ideal_plant.GetMyMutableContextFromRoot(context)
    controller_context = h.controller.GetMyContextFromRoot(context)
    plant_context = h.plant.CreateDefaultContext()
    n = limits.n_joints
    result = PlayArmResult()
    method = params.method
    resets = meshcat.GetButtonClicks(BUTTON_RESET)
    shown: list[str | None] = [None] * n
    for i in range(n):
        meshcat.SetObject(f"/play/joints/{i}", Sphere(0.045), OK)

    def event(kind: str, **info) -> None:
        result.events.append({"t": round(context.get_time(), 4), "kind": kind, **info})

    def reset() -> None:
        ideal_context.SetContinuousState(np.concatenate([robot.q0, np.zeros(n)]))
        simulator.Initialize()
        h.controller.reset_excess()

    reset()
    if params.record:
        h.visualizer.StartRecording(set_transforms_while_recording=True)
    recording = params.record
    start = time.perf_counter()
    steps_per_poll = round(params.poll_period / params.dt)
    try:
        while params.duration is None or context.get_time() < params.duration - 1e-9:
            if recording and context.get_time() >= params.record_seconds - 1e-9:
                # The replay embeds every recorded frame: stop at the window so it stays small.
                h.visualizer.StopRecording()
                recording = False
                event("recording stopped", after_s=params.record_seconds)
            t_next = context.get_time() + steps_per_poll * params.dt
            if params.duration is not None:
                t_next = min(t_next, params.duration)
            simulator.AdvanceTo(t_next)
            x = ideal_context.get_continuous_state_vector().CopyToVector()
            q = x[:n]
            excess = result.max_excess_by_method.get(method, np.zeros(n))
            result.max_excess_by_method[method] = np.maximum(excess, h.controller.max_excess)
            states = joint_states(q, limits, params.warning_fraction)
            h.plant.SetPositions(plant_context, q)
            for i, joint in enumerate(h.joints):
                X = joint.frame_on_child().CalcPoseInWorld(plant_context)
                meshcat.SetTransform(f"/play/joints/{i}", X)
                if states[i] != shown[i]:
                    colour = {"ok": OK, "near": NEAR, "past": PAST}[states[i]]
                    meshcat.SetProperty(
                        f"/play/joints/{i}",
                        "color",
                        [colour.r(), colour.g(), colour.b(), colour.a()],
                    )
                    shown[i] = states[i]
            lb, ub = h.controller.bounds(*probe_state(limits))
            result.trace.append(
                {
                    "t": context.get_time(),
                    "method": method,
                    "level": level,
                    "q": q.copy(),
                    # what the QP is steering to, and where the end effector is (world, m)
                    "target": h.controller.GetInputPort("target_position").Eval(controller_context),
                    "ee": h.ee_frame.CalcPoseInWorld(plant_context).translation(),
                    "bounds_at_probe": (lb, ub),  # see probe_state
                    "joint_states": states,
                }
            )
            if on_poll is not None:
                on_poll(context.get_time(), result)

            new_method = METHODS[round(meshcat.GetSliderValue(SLIDER_METHOD))]
            new_level = round(meshcat.GetSliderValue(SLIDER_LEVEL), 6)
            if (new_method, new_level) != (method, level):
                fparams, w_max = filter_params(limits, params.dt, new_method, new_level)
                h.controller.set_filter(fparams)
                h.disturbance.w_max = w_max
                method, level = new_method, new_level
                h.controller.reset_excess()
                event("filter", method=method, level=level)
            clicks = meshcat.GetButtonClicks(BUTTON_RESET)
            if clicks != resets:
                resets = clicks
                event("episode reset")
                reset()
            result.simulated_time = context.get_time()
            if stop is not None and stop(result):
                break
    except KeyboardInterrupt:
        event("stopped", reason="Ctrl-C")
    finally:
        result.wall_time = time.perf_counter() - start
    if params.record:
        if recording:
            h.visualizer.StopRecording()
        h.visualizer.PublishRecording()
    return result
