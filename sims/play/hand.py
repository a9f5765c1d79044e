"""``rdex play hand``: the hand-object contact simulation live in Meshcat, driven by sliders.

The diagram is the closed loop of ``sims.hand.closed_loop`` (discrete SAP plant, point contact,
``ObjectStateFeedback``) with two changes:

* the reference comes from :class:`SliderReference`, a LeafSystem that reads the target-pose
  sliders every 10 ms and passes them through a first-order filter (time constant 0.3 s), so a
  jump of a slider becomes a smooth reference [r; r_dot] the controller can follow;
* the controller is :class:`LiveGainFeedback`, whose gain and squeeze can be replaced between
  simulation steps.

The play loop (:func:`run_play_hand`) advances the simulator in steps of ``poll_period`` (paced to
real time by Drake's ``set_target_realtime_rate``) and between two steps reads the other sliders:
squeeze, controller choice, D-region, contact offset delta. A region change (after the sliders
rest for ``debounce`` seconds of wall time) submits a re-synthesis to a background process
(``sims.play.resynth``); the loop keeps simulating and installs the gain when the worker returns a
CERTIFIED one for the region still selected. A region that is infeasible, or a synthesis that fails,
is shown in the control panel and the old gain stays. Every gain change happens on the simulation
thread between two ``AdvanceTo`` calls, under the controller's lock: no tick ever sees half a gain.

The true contact offset delta is where fingertip 2 touches the object; it cannot move mid-grasp
without the object slipping along the fingertip, so a change of the delta slider restarts the
episode from the grasp at the new delta (fingers at IK(x_o0, delta), object at x_o0, at rest).

Contact forces (green, ``force_scale`` m per N) and friction cones (grey wedges, mu of the model)
are drawn by ``systems.contact_overlay.ContactForceOverlay`` at 30 Hz from the plant's contact
results, live and into a ``--record``ed replay.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import MatrixGain
from robust_dexterity.models.checks import check_positive, check_range
from robust_dexterity.models.hand import set_hand_state
from robust_dexterity.sims.hand.closed_loop import (
    DIVERGED_DISTANCE,
    INITIAL_CONDITIONS,
    ClosedLoopConfig,
    add_hand_plant,
)
from robust_dexterity.sims.hand.gains import nominal_gain
from robust_dexterity.sims.play.resynth import (
    LIVE_CONTROLLERS,
    BackgroundSynthesizer,
    CertifiedGain,
)
from robust_dexterity.synthesis.dregion import DRegion
from robust_dexterity.synthesis.grasp import DELTA_RANGE, check_delta
from robust_dexterity.synthesis.hand_dynamics import inverse_kinematics
from robust_dexterity.synthesis.scenarios import POSE_BOX
from robust_dexterity.systems.contact_overlay import ContactForceOverlay
from robust_dexterity.systems.object_controller import ObjectControllerParams, ObjectStateFeedback

# The controller slider's values, in order.
CONTROLLER_CHOICES = ("nominal", *LIVE_CONTROLLERS)
CONTROLLER_LABELS = {"nominal": "nominal", "delta": "C^Delta", "feas": "C^Xi"}

SLIDER_DELTA = "delta: true contact offset (mm)"
SLIDER_X, SLIDER_Y, SLIDER_THETA = "target x (mm)", "target y (mm)", "target theta (deg)"
SLIDER_SQUEEZE = "squeeze (N)"
SLIDER_CONTROLLER = "controller: 0 nominal, 1 C^Delta, 2 C^Xi"
SLIDER_ALPHA, SLIDER_R, SLIDER_SECTOR = (
    "D-region alpha (1/s)",
    "D-region r (1/s)",
    "D-region theta (deg)",
)
BUTTON_RESTART = "restart episode"
STATUS_PREFIX = "status: "
SQUEEZE_RANGE = (0.06, 1.0)  # N; above the cone QP's f_min = 0.05 N
REGION_RANGES = {"alpha": (0.0, 8.0), "r": (1.0, 20.0), "theta_deg": (5.0, 85.0)}


@dataclass
class PlayHandParams:
    """A live session (SI units unless the name says otherwise)."""

    ic: int = 1  # initial condition of Sec. IV-D (the episode's start pose)
    delta_mm: float = 0.0  # initial true contact offset (mm)
    controller: str = "nominal"  # the gain at start; "delta"/"feas" are synthesized in background
    region: DRegion = field(default_factory=DRegion)  # initial D-region (paper Sec. IV-C)
    squeeze: float = 0.2  # N, nominal normal force per contact
    duration: float | None = None  # s of simulated time; None: until Ctrl-C (or ``stop``)
    realtime_rate: float = 1.0  # 0: as fast as possible
    poll_period: float = 0.05  # s of simulated time between two reads of the sliders
    target_time_constant: float = 0.3  # s, first-order filter from the sliders to r
    debounce: float = 0.5  # s of wall time the region sliders must rest before a synthesis
    force_scale: float = 0.05  # m per N of drawn contact force
    record: bool = False  # record the session for a replay (MeshcatVisualizer recording)
    # s of simulated time recorded from the start (a replay stays <= 10 MB: docs/play.md)
    record_seconds: float = 12.0

    def __post_init__(self) -> None:
        check_positive("record_seconds", self.record_seconds, "s")
        if self.ic not in INITIAL_CONDITIONS:
            raise ValueError(f"ic={self.ic!r}; valid initial conditions: 1, 2")
        check_delta(self.delta_mm * 1e-3, name="delta (mm -> m)")
        if self.controller not in CONTROLLER_CHOICES:
            raise ValueError(
                f"controller={self.controller!r}; valid: {', '.join(CONTROLLER_CHOICES)}"
            )
        if not isinstance(self.region, DRegion):
            raise ValueError(f"region must be a DRegion, got {type(self.region).__name__}")
        lo, hi = SQUEEZE_RANGE
        check_range("squeeze", self.squeeze, lo, hi, "N")
        if self.duration is not None:
            check_positive("duration", self.duration, "s", hint="or None: until Ctrl-C")
        check_positive("realtime_rate", self.realtime_rate, allow_zero=True)
        for name in ("poll_period", "target_time_constant", "force_scale"):
            check_positive(name, getattr(self, name))
        check_positive("debounce", self.debounce, "s", allow_zero=True)


class SliderReference(LeafSystem):
    """[r; r_dot] (output ``reference``, 6) following the target sliders through a first-order
    filter r_dot = (target - r) / tau; output ``target`` (3) is the sliders' pose (m, m, rad).

    The sliders are read in the periodic update (every ``period``), so the diagram's reference
    changes only at those ticks, like any sampled operator input."""

    def __init__(self, meshcat, x0, *, period: float = 0.01, time_constant: float = 0.3):
        super().__init__()
        self._meshcat = meshcat
        self._tau = float(time_constant)
        self._decay = math.exp(-period / self._tau)
        # [r (3), target (3)]
        self._state = self.DeclareDiscreteState(np.concatenate([x0, x0]))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("reference", 6, self._calc_reference)
        self.DeclareVectorOutputPort("target", 3, self._calc_target)

    def read_target(self) -> np.ndarray:
        return np.array(
            [
                self._meshcat.GetSliderValue(SLIDER_X) * 1e-3,
                self._meshcat.GetSliderValue(SLIDER_Y) * 1e-3,
                math.radians(self._meshcat.GetSliderValue(SLIDER_THETA)),
            ]
        )

    def reset(self, context, pose) -> None:
        """Reference and target both at ``pose`` (the start of an episode)."""
        self.GetMyMutableContextFromRoot(context).get_mutable_discrete_state(
            self._state
        ).SetFromVector(np.concatenate([pose, pose]))

    def _update(self, context, discrete_state):
        r = context.get_discrete_state(self._state).value()[:3]
        target = self.read_target()
        r = target + (r - target) * self._decay
        discrete_state.get_mutable_vector(self._state).SetFromVector(np.concatenate([r, target]))

    def _calc_reference(self, context, output):
        x = context.get_discrete_state(self._state).value()
        output.SetFromVector(np.concatenate([x[:3], (x[3:] - x[:3]) / self._tau]))

    def _calc_target(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._state).value()[3:])


class LiveGainFeedback(ObjectStateFeedback):
    """``ObjectStateFeedback`` whose parameters (gain, squeeze) can be replaced while a simulation
    runs. :meth:`update_params` validates the new parameters (``ObjectControllerParams``) and swaps
    them under a lock; the tick reads the parameters once, under the same lock."""

    def __init__(self, params: ObjectControllerParams):
        super().__init__(params)
        self._lock = threading.Lock()

    def update_params(self, **changes) -> ObjectControllerParams:
        new = dataclasses.replace(self.params, **changes)  # validates before anything changes
        with self._lock:
            self.replace_params(new)  # also rebuilds the per-tick fast path
        return new

    def _write(self, context, discrete_state, origin):
        with self._lock:
            super()._write(context, discrete_state, origin)


@dataclass
class PlayHandHandles:
    plant: object
    scene_graph: object
    hand: object
    controller: LiveGainFeedback
    reference: SliderReference
    visualizer: MeshcatVisualizer
    overlay: ContactForceOverlay
    config: ClosedLoopConfig


def add_hand_sliders(meshcat, params: PlayHandParams, x_o0) -> None:
    """The control panel: every slider with its range (Meshcat clamps values to it)."""
    lo, hi = POSE_BOX  # the poses the C^Xi scenarios cover
    meshcat.AddSlider(
        SLIDER_DELTA, DELTA_RANGE[0] * 1e3, DELTA_RANGE[1] * 1e3, 0.1, params.delta_mm
    )
    meshcat.AddSlider(SLIDER_X, lo[0] * 1e3, hi[0] * 1e3, 0.5, x_o0[0] * 1e3)
    meshcat.AddSlider(SLIDER_Y, lo[1] * 1e3, hi[1] * 1e3, 0.5, x_o0[1] * 1e3)
    meshcat.AddSlider(
        SLIDER_THETA, math.degrees(lo[2]), math.degrees(hi[2]), 0.5, math.degrees(x_o0[2])
    )
    meshcat.AddSlider(SLIDER_SQUEEZE, *SQUEEZE_RANGE, 0.01, params.squeeze)
    meshcat.AddSlider(
        SLIDER_CONTROLLER,
        0,
        len(CONTROLLER_CHOICES) - 1,
        1,
        CONTROLLER_CHOICES.index(params.controller),
    )
    for name, key, step in (
        (SLIDER_ALPHA, "alpha", 0.1),
        (SLIDER_R, "r", 0.1),
        (SLIDER_SECTOR, "theta_deg", 1.0),
    ):
        meshcat.AddSlider(name, *REGION_RANGES[key], step, getattr(params.region, key))
    meshcat.AddButton(BUTTON_RESTART)


def build_play_hand(params: PlayHandParams, meshcat) -> tuple[object, PlayHandHandles]:
    """The live closed loop: plant + scene graph, slider reference, live-gain controller, Meshcat."""
    config = ClosedLoopConfig(ic=params.ic, delta=params.delta_mm * 1e-3)
    builder = DiagramBuilder()
    plant, scene_graph, hand, hand_state = add_hand_plant(builder, config)

    controller = builder.AddNamedSystem(
        "controller",
        LiveGainFeedback(ObjectControllerParams(gain=nominal_gain(), normal_force=params.squeeze)),
    )
    reference = builder.AddNamedSystem(
        "slider_reference",
        SliderReference(meshcat, config.x_o0, time_constant=params.target_time_constant),
    )
    builder.Connect(hand_state.get_output_port(), controller.GetInputPort("hand_state"))
    builder.Connect(reference.GetOutputPort("reference"), controller.GetInputPort("reference"))
    route = np.zeros((plant.num_actuated_dofs(), 4))
    for k, joint in enumerate(hand.finger_joints):
        for a in plant.GetJointActuatorIndices():
            if plant.get_joint_actuator(a).joint().index() == joint.index():
                route[plant.get_joint_actuator(a).input_start(), k] = 1.0
    actuation = builder.AddNamedSystem("actuation", MatrixGain(route))
    builder.Connect(controller.GetOutputPort("joint_torque"), actuation.get_input_port())
    builder.Connect(actuation.get_output_port(), plant.get_actuation_input_port())
    # Keep the scene on an episode restart (Simulator.Initialize) instead of reloading it.
    visualizer = MeshcatVisualizer.AddToBuilder(
        builder,
        scene_graph,
        meshcat,
        MeshcatVisualizerParams(delete_on_initialization_event=False, publish_period=1.0 / 30.0),
    )
    overlay = builder.AddNamedSystem(
        "contact_overlay",
        ContactForceOverlay(
            meshcat,
            hand.fingertip_bodies,
            hand.object_body,
            config.geometry.friction,
            force_scale=params.force_scale,
            prefix="/play/contacts",
        ),
    )
    builder.Connect(plant.get_contact_results_output_port(), overlay.get_input_port())
    handles = PlayHandHandles(
        plant, scene_graph, hand, controller, reference, visualizer, overlay, config
    )
    return builder.Build(), handles


# ---- the play loop ------------------------------------------------------------------------------


@dataclass
class PlayHandResult:
    """What happened in a session: the events (gains installed or refused, restarts), and a trace
    sampled at every poll."""

    events: list[dict] = field(default_factory=list)
    trace: list[dict] = field(default_factory=list)  # t, target, reference, pose, controller
    installed: list[dict] = field(default_factory=list)  # every gain put in the controller
    refused: list[dict] = field(default_factory=list)  # regions that could not be certified
    episodes: int = 1
    status: str | None = None  # the status line last shown in the control panel
    gain: np.ndarray | None = None  # the controller's gain at the end (SI, (3, 6))
    simulated_time: float = 0.0
    wall_time: float = 0.0

    @property
    def realtime_factor(self) -> float:
        return self.simulated_time / self.wall_time if self.wall_time > 0 else 0.0


class _StatusLine:
    """A line of text in Meshcat's control panel: a button whose label is the status."""

    def __init__(self, meshcat):
        self._meshcat, self._text = meshcat, None

    def show(self, text: str) -> None:
        if text == self._text:
            return
        if self._text is not None:
            self._meshcat.DeleteButton(STATUS_PREFIX + self._text, strict=False)
        self._meshcat.AddButton(STATUS_PREFIX + text)
        self._text = text

    @property
    def text(self) -> str | None:
        return self._text


def _region_from_sliders(meshcat) -> DRegion | str:
    """The selected D-region, or the reason it is not one (r <= alpha)."""
    values = (
        meshcat.GetSliderValue(SLIDER_ALPHA),
        meshcat.GetSliderValue(SLIDER_SECTOR),
        meshcat.GetSliderValue(SLIDER_R),
    )
    try:
        return DRegion(
            alpha=round(values[0], 6), theta_deg=round(values[1], 6), r=round(values[2], 6)
        )
    except ValueError as err:
        return str(err)


def _region_text(region: DRegion) -> str:
    return f"alpha={region.alpha:g}, r={region.r:g}, theta={region.theta_deg:g} deg"


def run_play_hand(
    params: PlayHandParams,
    meshcat,
    *,
    on_poll: Callable[[float, PlayHandResult], None] | None = None,
    stop: Callable[[PlayHandResult], bool] | None = None,
    synthesizer: BackgroundSynthesizer | None = None,
) -> PlayHandResult:
    """Runs a live session until ``params.duration`` (simulated), ``stop(result)`` is true, or
    Ctrl-C. ``on_poll(t, result)`` is called at every poll (tests move sliders from it)."""
    x_o0 = INITIAL_CONDITIONS[params.ic][1]
    meshcat.DeleteAddedControls()
    add_hand_sliders(meshcat, params, x_o0)
    meshcat.SetCameraPose([-0.02, -0.07, 0.17], [-0.02, 0.04, 0.0])
    diagram, h = build_play_hand(params, meshcat)
    simulator = Simulator(diagram)
    simulator.set_target_realtime_rate(params.realtime_rate)
    context = simulator.get_mutable_context()
    plant_context = h.plant.GetMyMutableContextFromRoot(context)
    result = PlayHandResult()
    status = _StatusLine(meshcat)
    own_synthesizer = synthesizer is None
    synthesizer = BackgroundSynthesizer() if own_synthesizer else synthesizer
    certified: dict[tuple[str, DRegion], CertifiedGain] = {}
    failed: dict[tuple[str, DRegion], str] = {}
    pending: tuple[tuple[str, DRegion], object] | None = None
    installed_key: tuple = ("nominal", None)
    region_seen, region_since = None, time.perf_counter()
    delta_mm = params.delta_mm
    restarts = meshcat.GetButtonClicks(BUTTON_RESTART)

    def event(kind: str, **info) -> dict:
        entry = {"t": round(context.get_time(), 4), "kind": kind, **info}
        result.events.append(entry)
        return entry

    def start_episode(delta: float) -> None:
        q0 = inverse_kinematics(x_o0, delta * 1e-3, h.config.geometry)
        set_hand_state(h.plant, plant_context, h.hand, q0, x_o0, np.zeros(4), np.zeros(3))
        h.reference.reset(context, x_o0)
        for name, value in (
            (SLIDER_X, x_o0[0] * 1e3),
            (SLIDER_Y, x_o0[1] * 1e3),
            (SLIDER_THETA, math.degrees(x_o0[2])),
        ):
            meshcat.SetSliderValue(name, value)
        simulator.Initialize()  # the controller re-reads its rolling origin from this grasp

    def install(key, gain, **info) -> None:
        nonlocal installed_key
        h.controller.update_params(gain=gain)
        installed_key = key
        result.installed.append(event("gain installed", controller=key[0], **info))

    start_episode(delta_mm)
    if params.record:
        h.visualizer.StartRecording(set_transforms_while_recording=True)
        h.overlay.record_into(h.visualizer.get_mutable_recording())
    recording = params.record
    wall_start = time.perf_counter()
    try:
        while params.duration is None or context.get_time() < params.duration - 1e-9:
            if recording and context.get_time() >= params.record_seconds - 1e-9:
                # The replay embeds every recorded frame: stop at the window so it stays small.
                h.visualizer.StopRecording()
                h.overlay.stop_recording()
                recording = False
                event("recording stopped", after_s=params.record_seconds)
            t_next = context.get_time() + params.poll_period
            if params.duration is not None:
                t_next = min(t_next, params.duration)
            failure = None
            try:
                simulator.AdvanceTo(t_next)
            except RuntimeError as err:  # e.g. no squeeze keeps the commanded force in the cones
                failure = str(err).splitlines()[0]
            pose = np.array(
                [
                    *h.hand.object_joint.get_translation(plant_context),
                    h.hand.object_joint.get_rotation(plant_context),
                ]
            )
            ref = h.reference.GetOutputPort("reference").Eval(
                h.reference.GetMyContextFromRoot(context)
            )
            if failure is None and (
                not np.isfinite(pose).all()
                or np.linalg.norm(pose[:2] - ref[:2]) > DIVERGED_DISTANCE
            ):
                failure = "the object left the hand"
            result.trace.append(
                {
                    "t": context.get_time(),
                    "target": h.reference.read_target(),
                    "reference": ref[:3].copy(),
                    "pose": pose,
                    "controller": installed_key[0],
                    "squeeze": h.controller.params.normal_force,
                }
            )
            if on_poll is not None:
                on_poll(context.get_time(), result)

            # Operator inputs that restart the episode: delta, the restart button, a failure.
            new_delta = round(meshcat.GetSliderValue(SLIDER_DELTA), 6)
            clicks = meshcat.GetButtonClicks(BUTTON_RESTART)
            if failure is not None or new_delta != delta_mm or clicks != restarts:
                reason = failure or (
                    f"delta -> {new_delta:g} mm" if new_delta != delta_mm else "restart button"
                )
                delta_mm, restarts = new_delta, clicks
                event("episode restarted", reason=reason, delta_mm=delta_mm)
                result.episodes += 1
                start_episode(delta_mm)

            squeeze = round(meshcat.GetSliderValue(SLIDER_SQUEEZE), 6)
            if squeeze != h.controller.params.normal_force:
                h.controller.update_params(normal_force=squeeze)
                event("squeeze", normal_force=squeeze)

            # Gains: the chosen controller for the chosen region, only ever a certified one.
            choice = CONTROLLER_CHOICES[round(meshcat.GetSliderValue(SLIDER_CONTROLLER))]
            region = _region_from_sliders(meshcat)
            if region != region_seen:
                region_seen, region_since = region, time.perf_counter()
            if pending is not None and pending[1].done():
                key, future = pending
                pending = None
                try:
                    gain = future.result()
                    certified[key] = gain
                    event(
                        "certified",
                        controller=key[0],
                        region=_region_text(key[1]),
                        gamma=gain.gamma,
                        seconds=gain.seconds,
                    )
                except Exception as err:  # infeasible region, solver or verification failure
                    failed[key] = str(err).splitlines()[0]
                    result.refused.append(
                        event(
                            "refused",
                            controller=key[0],
                            region=_region_text(key[1]),
                            reason=failed[key],
                        )
                    )
            if choice == "nominal":
                if installed_key[0] != "nominal":
                    install(("nominal", None), nominal_gain())
                status.show("nominal gain (omega 6 rad/s, zeta 0.9)")
            elif isinstance(region, str):
                status.show(f"{region}; kept {CONTROLLER_LABELS[installed_key[0]]}")
            else:
                key = (choice, region)
                label = f"{CONTROLLER_LABELS[choice]} for {_region_text(region)}"
                kept = CONTROLLER_LABELS[installed_key[0]]
                if key in certified:
                    if installed_key != key:
                        gain = certified[key]
                        install(key, gain.gain, region=_region_text(region), gamma=gain.gamma)
                    status.show(f"{label}: certified, gamma* = {certified[key].gamma:.3g}")
                elif key in failed:
                    status.show(f"{label}: NOT certified ({failed[key]}); kept {kept}")
                elif pending is None:
                    if time.perf_counter() - region_since >= params.debounce:
                        pending = (key, synthesizer.submit(choice, region))
                        event("synthesis started", controller=choice, region=_region_text(region))
                        status.show(f"{label}: synthesizing; running {kept}")
                else:
                    status.show(
                        f"{CONTROLLER_LABELS[pending[0][0]]} for {_region_text(pending[0][1])}: "
                        f"synthesizing; running {kept}"
                    )
            result.status = status.text
            result.simulated_time = context.get_time()
            if stop is not None and stop(result):
                break
    except KeyboardInterrupt:
        event("stopped", reason="Ctrl-C")
    finally:
        result.wall_time = time.perf_counter() - wall_start
        result.gain = h.controller.params.gain.copy()
        if own_synthesizer:
            synthesizer.close()
    if params.record:
        if recording:
            h.visualizer.StopRecording()
            h.overlay.stop_recording()
        h.visualizer.PublishRecording()
    return result
