"""Benchmark of the robust viability bounds and filter on real arms (issue 15).

Measured in one process, printed, never asserted (timings on a shared machine are noisy; the
ratios are the point):

1. Bounds per call for the Panda's 7 joints and Baxter's 14: one vectorized
   ``acceleration_bounds`` call, a loop of single-joint library calls, and a scalar
   re-implementation of Del Prete et al.'s nominal algorithm (pure Python floats, one joint at a
   time, as their code is written; it lives here, not in the library). Target <= 20 us for 14.
2. The ideal-plant closed loop of ``rdex viability robot`` (joint task, sign disturbance):
   real-time factor (target >= 5) and wall time per control tick (bounds + filter + plant).
3. Torque-aware acceleration limits per arm: the certified scale (``method="interval"``,
   ``synthesis.torque_certificate``) against the sampled exact one (its conservatism), the
   cells and the time of the certificate beside the time of the sampled estimate (the
   baseline, same process), over the largest velocity box certified (``velocity_fraction``),
   and what happens over the full speed range.

Run: ``python -m robust_dexterity.sims.bench.robot [--quick]``.
"""

from __future__ import annotations

import math
import sys
import timeit

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from robust_dexterity.models import baxter, robots
from robust_dexterity.sims.common import bench_main
from robust_dexterity.sims.viability.robot import RobotStudyParams, build_robot_diagram, simulate
from robust_dexterity.synthesis.torque_bounds import derive_acceleration_limits
from robust_dexterity.synthesis.viability import (
    JointLimits,
    acceleration_bounds,
    discrete_time_condition,
    is_viable,
)
from robust_dexterity.systems.robot_filter import robot_joints

TARGET_US_14 = 20.0
TARGET_REALTIME_FACTOR = 5.0
# (robot, velocity fraction certified in docs/robot_filter.md); Baxter: its left arm.
TORQUE_CASES = (("ur5", 0.25), ("kinova", 1.0), ("panda", 0.1), ("baxter", 0.1))


def _del_prete_upper(q, v, q_max, v_max, a_max, dt):
    """Nominal upper bound of one joint (Alg. 1-3 with w = 0), scalar floats only."""
    gap = q_max - q
    # position (Alg. 1)
    a1 = -v / dt
    a3 = 2.0 * (gap - dt * v) / (dt * dt)
    if v > 0.0 and a3 < a1:
        pos = -v * v / (2.0 * max(gap, 1e-150))
    else:
        pos = a3
    vel = (v_max - v) / dt
    # viability (Alg. 2): v + dt a <= sqrt(2 a_max (gap - dt v - dt^2 a / 2))
    b = dt * (2.0 * v + a_max * dt)
    c = v * v - 2.0 * a_max * (gap - dt * v)
    disc = b * b - 4.0 * dt * dt * c
    via = -v / dt
    if disc >= 0.0:
        via = max(via, (-b + math.sqrt(disc)) / (2.0 * dt * dt))
    return min(pos, vel, via, a_max)


def del_prete_bounds(q, v, q_min, q_max, v_max, a_max, dt):
    """Per-joint loop of the nominal bounds with Alg. 4 outside the kernel (lists of floats)."""
    lb, ub = [], []
    for i in range(len(q)):
        qi, vi, lo, hi, vm, am = q[i], v[i], q_min[i], q_max[i], v_max[i], a_max[i]
        viable = (
            lo <= qi <= hi
            and abs(vi) <= vm
            and -math.sqrt(2.0 * am * (qi - lo)) <= vi <= math.sqrt(2.0 * am * (hi - qi))
        )
        if not viable:
            brake = -am if (qi > hi or vi > 0.0) else am
            lb.append(brake)
            ub.append(brake)
            continue
        u = _del_prete_upper(qi, vi, hi, vm, am, dt)
        low = -_del_prete_upper(-qi, -vi, -lo, vm, am, dt)
        lb.append(max(low, -am))
        ub.append(min(u, am))
    return lb, ub


def _states(limits: JointLimits, w_max, count: int, rng):
    """States in the *robust* kernel (outside it the bounds take the slower Alg. 4 path)."""
    out = []
    while len(out) < count:
        q = rng.uniform(limits.q_min, limits.q_max)
        v = rng.uniform(-limits.v_max, limits.v_max)
        if np.all(is_viable(q, v, limits, w_max)):
            out.append((q, v))
    return out


def _best(function, number: int) -> float:
    return min(timeit.repeat(function, number=number, repeat=5)) / number


def bench_bounds(name: str, limits: JointLimits, dt: float, number: int) -> dict:
    w = np.minimum(limits.a_max / 3.0, np.maximum(0.0, _admissible(limits, dt)))
    (q, v), *_ = _states(limits, w, 4, np.random.default_rng(0))
    singles = [limits.select(i) for i in range(limits.n_joints)]
    acceleration_bounds(q, v, limits, dt, w)
    vector = _best(lambda: acceleration_bounds(q, v, limits, dt, w), number)
    loop = _best(
        lambda: [acceleration_bounds(q[i], v[i], s, dt, w[i]) for i, s in enumerate(singles)],
        max(number // 10, 10),
    )
    args = [x.tolist() for x in (q, v, limits.q_min, limits.q_max, limits.v_max, limits.a_max)]
    scalar = _best(lambda: del_prete_bounds(*args, dt), number)
    return {
        "robot": name,
        "joints": limits.n_joints,
        "vectorized_us": vector * 1e6,
        "per_joint_loop_us": loop * 1e6,
        "del_prete_scalar_us": scalar * 1e6,
    }


def _admissible(limits, dt):
    return discrete_time_condition(limits, dt).admissible_ratio * limits.a_max


def bench_closed_loop(robot: str, duration: float) -> dict:
    params = RobotStudyParams(robot=robot, duration=duration)
    diagram, handles = build_robot_diagram(params, "ideal")
    run = simulate(diagram, handles, duration)
    m = run["metrics"]
    steps = m["steps"]
    return {
        "robot": robot,
        "realtime_factor": m["realtime_factor"],
        "tick_us": duration / m["realtime_factor"] / steps * 1e6,
        "violations": m["steps_in_violation"],
    }


def _arm_joints(robot: str):
    plant = MultibodyPlant(0.0)
    h = robots.add_robot(plant, robot)
    keep = baxter.LEFT_ARM_JOINT_NAMES if robot == "baxter" else None
    limits = {k: v for k, v in h.position_limits.items() if keep is None or k in keep}
    rj = robot_joints(plant, h.model_instance, 1.0, position_limits=limits, joints=keep)
    L = rj.limits
    args = (rj.velocity_indices, rj.position_indices, L.q_min, L.q_max, L.v_max, rj.effort)
    return plant, rj, args


def bench_torque(robot: str, fraction: float, iterations: int) -> dict:
    """Certified vs sampled scale over ``fraction`` of the speed range, and the full range."""
    plant, rj, args = _arm_joints(robot)
    out = {"robot": robot, "joints": len(rj.names), "velocity_fraction": fraction}
    for key, f in (("reduced", fraction), ("full", 1.0)):
        try:
            t0 = timeit.default_timer()
            derive_acceleration_limits(plant, *args, velocity_fraction=f, names=rj.names)
            t1 = timeit.default_timer()
            cert = derive_acceleration_limits(
                plant,
                *args,
                method="interval",
                velocity_fraction=f,
                iterations=iterations if key == "reduced" else 0,
                names=rj.names,
            )
            out[key] = {
                "certified_scale": cert.scale,
                "sampled_scale": cert.sampled_scale,
                "ratio": cert.scale / cert.sampled_scale,
                "cells": cert.cells,
                "certificate_s": cert.certificate.seconds,
                "sampled_s": t1 - t0,
            }
        except ValueError as error:
            out[key] = {"refused": str(error)}
    return out


def run(quick: bool = False) -> dict:
    number = 500 if quick else 3000
    panda = robots.urdf_limits("panda")
    panda_limits = JointLimits(
        panda.q_min, panda.q_max, panda.v_max, robots.acceleration_limits("panda")
    )
    baxter_limits = JointLimits.from_limits(baxter.baxter_arm_limits())
    duration = 1.0 if quick else 4.0
    return {
        "bounds": [
            bench_bounds("panda", panda_limits, 0.01, number),
            bench_bounds("baxter", baxter_limits, 0.01, number),
        ],
        "closed_loop": [bench_closed_loop(r, duration) for r in ("panda", "baxter")],
        "torque": [bench_torque(r, f, 2 if quick else 10) for r, f in TORQUE_CASES],
    }


def print_report(results: dict, file=None) -> None:
    file = file or sys.stdout
    print("bounds per call (best of 5), one process:", file=file)
    for b in results["bounds"]:
        print(
            f"  {b['robot']:7s} {b['joints']:2d} joints: vectorized {b['vectorized_us']:7.1f} us"
            f" | per-joint loop {b['per_joint_loop_us']:7.1f} us"
            f" ({b['per_joint_loop_us'] / b['vectorized_us']:.1f}x)"
            f" | Del Prete-style scalar {b['del_prete_scalar_us']:7.1f} us"
            f" ({b['del_prete_scalar_us'] / b['vectorized_us']:.2f}x)",
            file=file,
        )
    print(f"  target: <= {TARGET_US_14} us for 14 joints", file=file)
    print("ideal-plant closed loop (joint task, sign disturbance):", file=file)
    for c in results["closed_loop"]:
        print(
            f"  {c['robot']:7s} real-time factor {c['realtime_factor']:7.1f} "
            f"(target >= {TARGET_REALTIME_FACTOR}), {c['tick_us']:7.1f} us per 10 ms tick, "
            f"{c['violations']} steps in violation",
            file=file,
        )

    print("torque-aware acceleration limits (certified vs sampled exact scale):", file=file)
    for t in results.get("torque", []):
        for key in ("reduced", "full"):
            f = t["velocity_fraction"] if key == "reduced" else 1.0
            r = t[key]
            head = f"  {t['robot']:7s} {t['joints']} joints, |v| <= {f:g} v_max:"
            if "refused" in r:
                print(f"{head} refused: {r['refused']}", file=file)
                continue
            print(
                f"{head} certified {r['certified_scale']:.4g} / sampled {r['sampled_scale']:.4g}"
                f" = {r['ratio']:.3f}, {r['cells']} cells, {r['certificate_s']:.1f} s"
                f" ({r['certificate_s'] / r['sampled_s']:.1f}x the sampled estimate's"
                f" {r['sampled_s']:.1f} s)",
                file=file,
            )


def main(argv=None) -> int:
    return bench_main(
        "robust viability filter on real arms",
        run,
        print_report,
        argv,
        quick_help="fewer repetitions, 1 s closed loops",
    )


if __name__ == "__main__":
    sys.exit(main())
