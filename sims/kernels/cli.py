"""``rdex kernel pendulum | double-pendulum | gilbert-tan``: the viability kernels of thesis
chapter 3 (the studies live in ``sims.kernels.study``)."""

from __future__ import annotations

import argparse
from fractions import Fraction

import numpy as np
from robust_dexterity.sims.common import (
    add_meshcat_args,
    add_output_args,
    keep_meshcat_alive,
    output_dir,
    print_json,
    save_replay,
    start_meshcat,
    write_json,
)
from robust_dexterity.sims.kernels.study import (
    METHODS,
    double_pendulum_report,
    gilbert_tan_report,
    pendulum_report,
)
from robust_dexterity.synthesis import kernels as K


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


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"{text} must be > 0")
    return value


def _run_pendulum(args) -> int:
    out = output_dir(args.out)
    report = pendulum_report(args.length, args.method, args.threshold, out, args.cells)
    write_json(out / f"kernel_pendulum_l{args.length:g}.json", report)
    if args.json:
        print_json(report)
    else:
        print(
            f"pendulum l = {args.length:g} m: exact v(q=0) = {report['v_max_viable_at_q0_exact']:.4f}"
            f" rad/s, approx {report['v_max_viable_at_q0_approx']:.4f}, worst gap "
            f"{report['worst_gap_percent']:.3f} %, {report['box_count']} boxes/cells, "
            f"{1e3 * report['seconds']:.2f} ms"
        )
    return 0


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


def _run_double_pendulum(args) -> int:
    out = output_dir(args.out)
    meshcat = start_meshcat() if args.meshcat else None
    report = double_pendulum_report(out, num_sims=args.sims, meshcat=meshcat)
    write_json(out / "kernel_double_pendulum.json", report)
    if meshcat is not None:
        save_replay(meshcat, out / "kernel_double_pendulum_replay.html")
    if args.json:
        print_json(report)
    else:
        print(double_pendulum_summary(report))
    if meshcat is not None:
        keep_meshcat_alive(meshcat, hold=not args.no_hold)
    return 0


def _run_gilbert_tan(args) -> int:
    out = output_dir(args.out)
    report = gilbert_tan_report(out)
    write_json(out / "kernel_gilbert_tan.json", report)
    if args.json:
        print_json(report)
    else:
        print(
            f"Gilbert-Tan: t* = {report['horizon_t_star']}, {report['linear_programs']} LPs in "
            f"{report['seconds']:.3f} s (closed form {report['closed_form_seconds'] * 1e6:.1f} us)"
        )
    return 0


def register(subparsers, name: str, help_text: str) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(name, help=help_text, description=help_text)
    commands = parser.add_subparsers(dest="subcommand", metavar="SUBCOMMAND", required=True)

    pendulum = commands.add_parser(
        "pendulum", help="torque-limited pendulum of Sec. 3.4: exact, extended Bravo, certified"
    )
    pendulum.add_argument(
        "--length",
        type=_positive,
        default=K.THESIS_LENGTH,
        help="pendulum length in m: 1.5 as printed (default), 2.0 reproduces the reported 1.92",
    )
    pendulum.add_argument("--method", choices=METHODS, default="all")
    pendulum.add_argument(
        "--threshold",
        type=_threshold,
        default=None,
        help="Bravo threshold as a fraction of the ranges, e.g. 1/200 (default: 1/50, 1/200, 1/2000)",
    )
    pendulum.add_argument(
        "--cells", type=int, default=1000, help="cells of the certified inner kernel (default 1000)"
    )
    add_output_args(pendulum)
    pendulum.set_defaults(run=_run_pendulum)

    double = commands.add_parser(
        "double-pendulum",
        help="certified invariant set + torque-aware filter on a torque-limited double pendulum",
    )
    double.add_argument("--sims", type=int, default=6, help="simulations from the set (default 6)")
    add_meshcat_args(double, "show the first simulation")
    add_output_args(double)
    double.set_defaults(run=_run_double_pendulum)

    gilbert = commands.add_parser("gilbert-tan", help="Sec. 3.2.1: LP admissible set, [2, 5, 10]")
    add_output_args(gilbert)
    gilbert.set_defaults(run=_run_gilbert_tan)
    return parser
