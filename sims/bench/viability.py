"""Benchmark of the viability bounds and filter on Baxter's 14 arm joints.

Measures, in one run on this machine (numbers are printed, never asserted):

1. ``acceleration_bounds`` for the 14 joints per call: one vectorized call vs a loop of 14
   single-joint calls (the ratio is the point; target <= 20 us per 14-joint call).
2. The filter's cost per control tick inside a diagram: a ``RobustViabilityFilter`` with fixed
   inputs advanced tick by tick, against Drake's C++ ``ZeroOrderHold`` of the same size as the
   baseline of a discrete system doing nothing.
3. Closed-loop real-time factors of the Baxter joint-space test (ideal plant, target >= 5; and
   the multibody plant for reference).

Run: ``python -m sims.bench_viability [--quick]``.
"""

from __future__ import annotations

import sys
import timeit

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.primitives import ZeroOrderHold
from robust_dexterity.models import baxter
from robust_dexterity.sims.common import bench_main
from robust_dexterity.sims.viability.arm import (
    ArmJointParams,
    DisturbanceParams,
    build_arm_joint_diagram,
    simulate,
)
from robust_dexterity.synthesis.viability import JointLimits, acceleration_bounds, is_viable
from robust_dexterity.systems.viability_filter import RobustViabilityFilter, ViabilityFilterParams

TARGET_US_PER_CALL = 20.0
TARGET_REALTIME_FACTOR = 5.0


def _viable_states(limits, w_max, count: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """``count`` random (q, v) rows of 14 joints, each inside the robust kernel."""
    qs, vs = [], []
    while len(qs) < count:
        q = rng.uniform(limits.q_min, limits.q_max)
        v = rng.uniform(-limits.v_max, limits.v_max)
        if np.all(is_viable(q, v, limits, w_max)):
            qs.append(q)
            vs.append(v)
    return np.array(qs), np.array(vs)


def _best_of(function, number: int, repeat: int = 5) -> float:
    """Seconds per call: the best of ``repeat`` timings of ``number`` calls."""
    return min(timeit.repeat(function, number=number, repeat=repeat)) / number


def bench_bounds(number: int = 2000, dt: float = 0.05, seed: int = 0) -> dict:
    limits = JointLimits.from_limits(baxter.baxter_arm_limits())
    w_max = ViabilityFilterParams(limits, dt, _capped_w(limits, dt), "robust").w_max
    q, v = _viable_states(limits, w_max, 64, np.random.default_rng(seed))
    singles = [limits.select(i) for i in range(limits.n_joints)]
    state = {"k": 0}

    def vectorized():
        k = state["k"] = (state["k"] + 1) % len(q)
        acceleration_bounds(q[k], v[k], limits, dt, w_max, "robust", check_condition=False)

    def per_joint():
        k = state["k"] = (state["k"] + 1) % len(q)
        for i, single in enumerate(singles):
            acceleration_bounds(
                q[k, i], v[k, i], single, dt, w_max[i], "robust", check_condition=False
            )

    # Same answers first: the loop is a baseline, not a different computation.
    lb, ub = acceleration_bounds(q[0], v[0], limits, dt, w_max, "robust", check_condition=False)
    for i, single in enumerate(singles):
        lbi, ubi = acceleration_bounds(
            q[0, i], v[0, i], single, dt, w_max[i], "robust", check_condition=False
        )
        if not (np.isclose(lbi, lb[i]) and np.isclose(ubi, ub[i])):
            raise RuntimeError(f"per-joint bounds differ from the vectorized ones on joint {i}")
    t_vec = _best_of(vectorized, number)
    t_loop = _best_of(per_joint, max(number // 14, 20))
    return {
        "vectorized_us_per_14_joint_call": t_vec * 1e6,
        "per_joint_loop_us_per_14_joints": t_loop * 1e6,
        "loop_over_vectorized": t_loop / t_vec,
        "target_us": TARGET_US_PER_CALL,
        "meets_target": bool(t_vec * 1e6 <= TARGET_US_PER_CALL),
    }


def _capped_w(limits, dt):

    return DisturbanceParams().w_max(limits, dt)[0]


def _ticks_per_second(system, fix_inputs, ticks: int, dt: float) -> float:
    """Wall seconds per periodic tick of ``system`` advanced alone with fixed inputs."""
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    fix_inputs(system, context)
    simulator.Initialize()
    start = timeit.default_timer()
    simulator.AdvanceTo(ticks * dt)
    return (timeit.default_timer() - start) / ticks


def bench_filter_tick(ticks: int = 2000, dt: float = 0.05) -> dict:
    limits = JointLimits.from_limits(baxter.baxter_arm_limits())
    params = ViabilityFilterParams(limits, dt, _capped_w(limits, dt), "robust")
    q0 = baxter.default_arm_configuration()
    x0 = np.concatenate([q0, np.zeros(14)])

    def fix_filter(system, context):
        system.GetInputPort("state").FixValue(context, x0)
        system.GetInputPort("desired_acceleration").FixValue(context, np.full(14, 5.0))

    def fix_hold(system, context):
        system.get_input_port().FixValue(context, np.full(14, 5.0))

    t_filter = _ticks_per_second(RobustViabilityFilter(params), fix_filter, ticks, dt)
    t_hold = _ticks_per_second(ZeroOrderHold(dt, 14), fix_hold, ticks, dt)
    return {
        "filter_us_per_tick": t_filter * 1e6,
        "zero_order_hold_us_per_tick": t_hold * 1e6,
        "filter_over_zero_order_hold": t_filter / t_hold,
    }


def bench_closed_loop(duration: float = 20.0) -> dict:

    out = {}
    for plant, seconds in (("ideal", duration), ("multibody", min(duration, 4.0))):
        params = ArmJointParams(duration=seconds)
        diagram, handles = build_arm_joint_diagram(params, "robust", plant)
        run = simulate(diagram, handles, seconds)
        out[f"{plant}_realtime_factor"] = run.realtime_factor
        out[f"{plant}_simulated_s"] = seconds
    out["target_realtime_factor_ideal"] = TARGET_REALTIME_FACTOR
    out["meets_target"] = bool(out["ideal_realtime_factor"] >= TARGET_REALTIME_FACTOR)
    return out


def run(quick: bool = False) -> dict:
    scale = 10 if quick else 1
    return {
        "bounds": bench_bounds(number=2000 // scale),
        "filter_tick": bench_filter_tick(ticks=2000 // scale),
        "closed_loop": bench_closed_loop(duration=20.0 / scale),
    }


def print_report(results: dict, file=None) -> None:
    file = file or sys.stdout
    b, f, c = results["bounds"], results["filter_tick"], results["closed_loop"]
    print("Baxter viability benchmark (14 arm joints, robust bounds, dt = 0.05 s)", file=file)
    print(
        f"  bounds, vectorized:       {b['vectorized_us_per_14_joint_call']:8.1f} us / 14-joint "
        f"call (target <= {b['target_us']:.0f} us: {'met' if b['meets_target'] else 'NOT met'})",
        file=file,
    )
    print(
        f"  bounds, per-joint loop:   {b['per_joint_loop_us_per_14_joints']:8.1f} us / 14 joints "
        f"({b['loop_over_vectorized']:.1f}x the vectorized call)",
        file=file,
    )
    print(
        f"  filter tick in a diagram: {f['filter_us_per_tick']:8.1f} us "
        f"(ZeroOrderHold baseline {f['zero_order_hold_us_per_tick']:.1f} us, "
        f"{f['filter_over_zero_order_hold']:.1f}x)",
        file=file,
    )
    print(
        f"  closed loop, ideal plant: real-time factor {c['ideal_realtime_factor']:8.1f} "
        f"(target >= {c['target_realtime_factor_ideal']:.0f}: "
        f"{'met' if c['meets_target'] else 'NOT met'})",
        file=file,
    )
    print(
        f"  closed loop, multibody:   real-time factor {c['multibody_realtime_factor']:8.1f}",
        file=file,
    )


def main(argv=None) -> int:
    return bench_main(
        __doc__.splitlines()[0], run, print_report, argv, quick_help="10x fewer repetitions"
    )


if __name__ == "__main__":
    sys.exit(main())
