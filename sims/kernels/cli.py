"""``rdex kernel pendulum | double-pendulum | gilbert-tan``: the viability kernels of thesis
chapter 3 (schemas in ``params.py``, studies in ``study.py``), written under ``<out>/kernels/``
as ``rdex demo`` does.
"""

from __future__ import annotations

import argparse
from fractions import Fraction

import numpy as np
from robust_dexterity.sims.command import Command, add_flag, run_study_command
from robust_dexterity.sims.common import to_jsonable
from robust_dexterity.sims.kernels.params import (
    METHODS,
    DoublePendulumParams,
    GilbertTanParams,
    PendulumParams,
)
from robust_dexterity.sims.kernels.study import (
    double_pendulum_report,
    gilbert_tan_report,
    pendulum_report,
)

FOLDER = "kernels"  # the same folder as `rdex demo`


def _threshold(text: str) -> float:
    try:
        value = float(Fraction(text))
    except (ValueError, ZeroDivisionError) as err:
        raise argparse.ArgumentTypeError(
            f"threshold {text!r} is not a number or a fraction like 1/200"
        ) from err
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"threshold {text} must be in (0, 1), e.g. 1/200")
    return value


def _register_pendulum(parser) -> None:
    add_flag(
        parser,
        "--length",
        "length",
        type=float,
        help="pendulum length in m: 1.5 as printed (default), 2.0 reproduces the reported 1.92",
    )
    add_flag(parser, "--method", "method", choices=METHODS, help="kernels to compute (all)")
    add_flag(
        parser,
        "--threshold",
        "threshold",
        type=_threshold,
        help="Bravo threshold as a fraction of the ranges, e.g. 1/200 (default: 1/50, 1/200, 1/2000)",
    )
    add_flag(
        parser, "--cells", "cells", type=int, help="cells of the certified inner kernel (1000)"
    )


def _pendulum_text(report: dict) -> str:
    return (
        f"pendulum l = {report['length_m']:g} m: exact v(q=0) = "
        f"{report['v_max_viable_at_q0_exact']:.4f} rad/s, approx "
        f"{report['v_max_viable_at_q0_approx']:.4f}, worst gap {report['worst_gap_percent']:.3f} %, "
        f"{report['box_count']} boxes/cells, {1e3 * report['seconds']:.2f} ms"
    )


def _run_pendulum(args) -> int:
    return run_study_command(
        args,
        # The command's tail adds to the printed payload: it gets the plain dict.
        lambda p, ctx: to_jsonable(
            pendulum_report(p.length, p.method, p.threshold, ctx.out, p.cells)
        ),
        folder=FOLDER,
        json_name=lambda p, report: f"kernel_pendulum_l{p.length:g}.json",
        text=_pendulum_text,
    )


def double_pendulum_summary(report: dict) -> str:
    """One line of the double-pendulum report for the terminal."""
    sims = report["simulations"]
    certified = report["certified"]["position_dependent"]
    return (
        f"double pendulum: braking authority up >= {np.round(certified['accel_up_min'], 3)}, "
        f"down >= {np.round(certified['accel_down_min'], 3)} rad/s^2, w_max = "
        f"{np.round(certified['w_max'], 3)}; certified {report['grid_states_in_certified_set']}"
        f" of {report['grid_states_viable_union']} viable grid states; sims: max violation "
        f"{sims['max_limit_violation']:.2e}, saturation acted: {sims['saturation_acted']}"
    )


def _register_double_pendulum(parser) -> None:
    add_flag(parser, "--sims", "sims", type=int, help="simulations from the set (6)")
    add_flag(parser, "--duration", "duration", type=float, help="seconds per simulation (2)")


def _run_double_pendulum(args) -> int:
    return run_study_command(
        args,
        lambda p, ctx: to_jsonable(
            double_pendulum_report(
                ctx.out, num_sims=p.sims, duration=p.duration, meshcat=ctx.meshcat
            )
        ),
        folder=FOLDER,
        json_name="kernel_double_pendulum.json",
        replay="kernel_double_pendulum_replay.html",
        text=double_pendulum_summary,
    )


def _gilbert_tan_text(report: dict) -> str:
    return (
        f"Gilbert-Tan: t* = {report['horizon_t_star']}, {report['linear_programs']} LPs in "
        f"{report['seconds']:.3f} s (closed form {report['closed_form_seconds'] * 1e6:.1f} us)"
    )


def _run_gilbert_tan(args) -> int:
    return run_study_command(
        args,
        lambda p, ctx: to_jsonable(gilbert_tan_report(ctx.out)),
        folder=FOLDER,
        json_name="kernel_gilbert_tan.json",
        text=_gilbert_tan_text,
    )


COMMANDS = {
    "pendulum": Command(
        help="torque-limited pendulum of Sec. 3.4: exact, extended Bravo, certified",
        schema=PendulumParams,
        register=_register_pendulum,
        run=_run_pendulum,
    ),
    "double-pendulum": Command(
        help="certified invariant set + torque-aware filter on a torque-limited double pendulum",
        schema=DoublePendulumParams,
        register=_register_double_pendulum,
        run=_run_double_pendulum,
        meshcat="show the first simulation; save a replay HTML",
    ),
    "gilbert-tan": Command(
        help="Sec. 3.2.1: LP admissible set, [2, 5, 10]",
        schema=GilbertTanParams,
        register=lambda parser: None,
        run=_run_gilbert_tan,
    ),
}
