"""Benchmark of the closed-loop hand simulation (``rdex`` does not run this; ``python -m
robust_dexterity.sims.bench.hand_sim [--quick]`` or ``pytest -m bench -s``). Numbers are printed,
never asserted.

This machine's speed moves by up to 2x within an hour, so one run of each says little. Each of
``REPEATS`` repeats runs, one after the other (so each pair shares the machine's speed):

1. the closed loop of ``sims.hand.closed_loop`` (SAP plant at 1 ms, the controller at 1 kHz, the
   contact monitor and the logs): real-time factor, median over the repeats (best and worst
   printed too), against ``TARGET_REAL_TIME_FACTOR``;
2. the baselines, with no Python in the loop: the same plant with a constant squeeze torque from a
   ``ConstantVectorSource`` (the issue's "plant alone"), and the same plant replaying that
   repeat's closed-loop torques (a zero-order-hold ``TrajectorySource``: the same physics, so its
   real-time factor bounds what any controller can reach);
3. the replayed torques with the contact monitor and its 1 ms log added: the monitor's cost per
   tick inside the loop, and by difference the controller's, the reference's and the logs'.

The closed loop's ratio to the plant alone (median of the repeats' ratios) times
``ISSUE_PLANT_ALONE_REAL_TIME_FACTOR`` is its real-time factor at the speed of the machine the
issue measured on. Once each after the repeats:

4. the closed loop with the controller at 500 Hz (``control_period=2e-3``) and with the reference
   law in the controller (``reference_law=True``, the baseline of the fast path);
5. one controller tick in microseconds: the compiled tick as ``ObjectStateFeedback`` calls it
   (into preallocated outputs), the same through ``_FastLaw.__call__`` (which builds its arrays),
   and the reference ``control_law`` (the ratio is the speed-up of the tick);
6. one evaluation of the contact monitor's output (``FingertipContactMonitor``, Python reading
   Drake's ``ContactResults``) outside the loop, on a grasp in contact.

Target (issue 14): the closed loop at 1 kHz with the scenario controller at >= 5x real time.
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder
from pydrake.systems.primitives import (
    ConstantVectorSource,
    MatrixGain,
    TrajectorySource,
    VectorLogSink,
)
from pydrake.trajectories import PiecewisePolynomial
from robust_dexterity.models.hand import (
    Q_EQ,
    XO_EQ,
    add_hand_and_object,
    hand_actuation_routing,
    set_hand_state,
)
from robust_dexterity.sims.common import bench_main
from robust_dexterity.sims.hand.closed_loop import (
    ClosedLoopConfig,
    add_hand_plant,
    build_closed_loop,
    run_closed_loop,
)
from robust_dexterity.sims.hand.gains import controller_params, nominal_gain
from robust_dexterity.synthesis.hand_dynamics import equilibrium_torques, inverse_kinematics
from robust_dexterity.systems.contact_monitor import FingertipContactMonitor
from robust_dexterity.systems.object_controller import _FastLaw, control_law

TARGET_REAL_TIME_FACTOR = 5.0
# Issue 14 measured the plant alone (the constant squeeze of _plant_only_rtf) at 9.5x real time.
ISSUE_PLANT_ALONE_REAL_TIME_FACTOR = 9.5
REPEATS = 5
QUICK_REPEATS = 3


def _plant_only_rtf(duration: float) -> float:

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(
        MultibodyPlantConfig(
            time_step=1e-3, discrete_contact_approximation="sap", contact_model="point"
        ),
        builder,
    )
    hand = add_hand_and_object(plant)
    plant.Finalize()
    tau = equilibrium_torques(XO_EQ, 0.0, 0.2)
    source = builder.AddSystem(ConstantVectorSource(tau))
    builder.Connect(source.get_output_port(), plant.get_actuation_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    set_hand_state(
        plant, plant.GetMyMutableContextFromRoot(context), hand, inverse_kinematics(XO_EQ), XO_EQ
    )
    return _timed(Simulator(diagram, context), duration)


def _replayed_torques_rtf(result, *, contact_monitor: bool = False) -> float:
    """The closed loop's plant driven by that run's own torques, held per tick: its physics.
    ``contact_monitor`` adds the closed loop's ``FingertipContactMonitor`` with a log sink of its
    output at the closed loop's log period."""
    builder = DiagramBuilder()
    plant, _, hand, _ = add_hand_plant(builder, result.config)
    if contact_monitor:
        monitor = builder.AddSystem(
            FingertipContactMonitor(hand.fingertip_bodies, hand.object_body)
        )
        builder.Connect(plant.get_contact_results_output_port(), monitor.get_input_port())
        log = builder.AddSystem(
            VectorLogSink(monitor.get_output_port().size(), result.config.log_period)
        )
        builder.Connect(monitor.get_output_port(), log.get_input_port())
    held = PiecewisePolynomial.ZeroOrderHold(result.times, result.torque.T)
    source = builder.AddSystem(TrajectorySource(held))
    actuation = builder.AddSystem(MatrixGain(hand_actuation_routing(plant, hand)))
    builder.Connect(source.get_output_port(), actuation.get_input_port())
    builder.Connect(actuation.get_output_port(), plant.get_actuation_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    config = result.config
    set_hand_state(plant, plant.GetMyMutableContextFromRoot(context), hand, config.q0, config.x_o0)
    return _timed(Simulator(diagram, context), config.duration)


def _timed(simulator, duration: float) -> float:
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    return duration / (time.perf_counter() - start)


def _contact_monitor_us(params, evaluations: int) -> float:
    """One ``FingertipContactMonitor`` output evaluation (us) at t = 0.1 s of the closed loop."""
    config = ClosedLoopConfig(ic=1, duration=0.1)
    diagram, handles = build_closed_loop(config, params)
    context = diagram.CreateDefaultContext()
    plant_context = handles.plant.GetMyMutableContextFromRoot(context)
    set_hand_state(handles.plant, plant_context, handles.hand, config.q0, config.x_o0)
    simulator = Simulator(diagram, context)
    simulator.Initialize()
    simulator.AdvanceTo(config.duration)
    monitor = diagram.GetSubsystemByName("contact_monitor")
    monitor_context = monitor.GetMyContextFromRoot(context)
    output = BasicVector(monitor.get_output_port().size())
    start = time.perf_counter()
    for _ in range(evaluations):
        monitor._calc(monitor_context, output)  # the calculation itself, not the output's cache
    return 1e6 * (time.perf_counter() - start) / evaluations


def _per_tick_us(real_time_factor: float) -> float:
    """Wall time of one 1 ms tick (us) at ``real_time_factor``."""
    return 1e3 / real_time_factor


def _repeated_loops(params, duration: float, repeats: int) -> dict[str, np.ndarray]:
    """Real-time factors of the closed loop and its baselines, ``repeats`` times, interleaved."""
    series = {"closed_loop": [], "plant_only": [], "replayed": [], "replayed_monitor": []}
    for _ in range(repeats):
        result = run_closed_loop(ClosedLoopConfig(ic=1, duration=duration), params)
        series["closed_loop"].append(result.metrics["real_time_factor"])
        series["plant_only"].append(_plant_only_rtf(duration))
        series["replayed"].append(_replayed_torques_rtf(result))
        series["replayed_monitor"].append(_replayed_torques_rtf(result, contact_monitor=True))
    return {name: np.array(values) for name, values in series.items()}


def run(quick: bool = False) -> dict:

    duration = 2.0 if quick else 6.0
    repeats = QUICK_REPEATS if quick else REPEATS
    params = controller_params(nominal_gain())
    loops = _repeated_loops(params, duration, repeats)
    closed, plant_only = loops["closed_loop"], loops["plant_only"]
    replayed, replayed_monitor = loops["replayed"], loops["replayed_monitor"]
    rtf = float(np.median(closed))
    over_plant = float(np.median(closed / plant_only))
    at_issue_speed = over_plant * ISSUE_PLANT_ALONE_REAL_TIME_FACTOR
    tick, tick_replayed = _per_tick_us(closed), _per_tick_us(replayed)
    tick_monitor = _per_tick_us(replayed_monitor)

    slower = run_closed_loop(
        ClosedLoopConfig(ic=1, duration=duration),
        controller_params(nominal_gain(), control_period=2e-3),
    ).metrics["real_time_factor"]
    rtf_reference = run_closed_loop(
        ClosedLoopConfig(ic=1, duration=duration), params, reference_law=True
    ).metrics["real_time_factor"]
    reference = np.concatenate([XO_EQ, np.zeros(3)])
    origin = (Q_EQ, 0.0)
    ticks = 500 if quick else 2000
    start = time.perf_counter()
    for _ in range(ticks):
        control_law(Q_EQ, np.zeros(4), reference, params, None, origin)
    tick_us = 1e6 * (time.perf_counter() - start) / ticks
    fast = _FastLaw(params)
    start = time.perf_counter()
    for _ in range(ticks):
        fast(Q_EQ, np.zeros(4), reference, None, origin)
    call_us = 1e6 * (time.perf_counter() - start) / ticks
    hand = np.concatenate([Q_EQ, np.zeros(4)])
    origin_vector = np.append(Q_EQ, 0.0)
    origin_vector.setflags(write=False)  # as ObjectStateFeedback reads it from its state
    outputs = np.empty(4), np.empty(6), np.empty(4), np.empty(1)
    feedforward = np.empty(0)
    start = time.perf_counter()
    for _ in range(ticks):
        fast.write(hand, reference, origin_vector, feedforward, *outputs)
    fast_us = 1e6 * (time.perf_counter() - start) / ticks
    monitor_us = _contact_monitor_us(params, ticks)
    return {
        "closed_loop": {
            "simulated_s": duration,
            "repeats": float(repeats),
            "real_time_factor": rtf,
            "best_real_time_factor": float(closed.max()),
            "worst_real_time_factor": float(closed.min()),
            "target_real_time_factor": TARGET_REAL_TIME_FACTOR,
            "meets_target": float(rtf >= TARGET_REAL_TIME_FACTOR),
        },
        "baseline_plant_only": {
            "real_time_factor": float(np.median(plant_only)),
            "closed_loop_over_baseline": over_plant,
            "issue_plant_alone_real_time_factor": ISSUE_PLANT_ALONE_REAL_TIME_FACTOR,
            "closed_loop_at_issue_speed": at_issue_speed,
            "meets_target_at_issue_speed": float(at_issue_speed >= TARGET_REAL_TIME_FACTOR),
        },
        "baseline_replayed_torques": {
            "real_time_factor": float(np.median(replayed)),
            "closed_loop_over_baseline": float(np.median(closed / replayed)),
        },
        "per_tick_microseconds": {
            "closed_loop": float(np.median(tick)),
            "plant_step_replayed": float(np.median(tick_replayed)),
            "contact_monitor_in_loop": float(np.median(tick_monitor - tick_replayed)),
            "controller_reference_and_logs": float(np.median(tick - tick_monitor)),
        },
        "closed_loop_reference_law": {
            "real_time_factor": rtf_reference,
            "fast_over_reference": rtf / rtf_reference,
        },
        "closed_loop_500Hz_controller": {
            "real_time_factor": slower,
            "over_1kHz": slower / rtf,
        },
        "controller_tick": {
            "microseconds": fast_us,
            "fast_law_call_microseconds": call_us,
            "reference_law_microseconds": tick_us,
            "reference_over_fast": tick_us / fast_us,
            "share_of_1ms_period": fast_us / 1000.0,
        },
        "contact_monitor": {"microseconds": monitor_us},
    }


def print_report(results: dict) -> None:
    for section, values in results.items():
        print(section)
        for key, value in values.items():
            print(f"  {key}: {value:.4g}")


def main(argv=None) -> int:
    return bench_main(
        __doc__.splitlines()[0],
        run,
        print_report,
        argv,
        quick_help=f"{QUICK_REPEATS} repeats of 2 s instead of {REPEATS} of 6 s",
    )


if __name__ == "__main__":
    raise SystemExit(main())
