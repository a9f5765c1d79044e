"""``rdex hand sim | figures | montecarlo``: the closed-loop subcommands of the ``hand`` group
(registered by ``sims.hand_cli``). Heavy imports happen inside the commands."""

from __future__ import annotations

import math
import sys

from sims.common import (
    add_meshcat_args,
    add_output_args,
    keep_meshcat_alive,
    output_dir,
    print_json,
    save_replay,
    start_meshcat,
    write_json,
)

CONTROLLER_CHOICES = ("delta", "feas", "opt", "nominal")


def run_sim(args) -> int:
    import numpy as np

    from sims.hand_closed_loop import (
        ClosedLoopConfig,
        controller_gain,
        controller_params,
        run_closed_loop,
        stroboscopic_figure,
        tracking_figure,
    )

    out = output_dir(args.out, "hand")
    # Bad input first, before any synthesis runs.
    config = ClosedLoopConfig(ic=args.ic, delta=args.delta * 1e-3, duration=args.duration)
    gain, info = controller_gain(args.controller, args.out, _synthesis(args))
    meshcat = start_meshcat() if args.meshcat else None
    result = run_closed_loop(config, controller_params(gain), meshcat)
    stem = f"sim_ic{args.ic}_{args.controller}_delta{args.delta:g}mm"
    payload = {
        "controller": info,
        "gain": np.asarray(gain),
        "metrics": result.metrics,
        "figures": {
            "tracking": tracking_figure(
                {args.controller: result}, out / f"{stem}_tracking.png", f"IC{args.ic}, {stem}"
            ),
            "strobe": stroboscopic_figure(result, out / f"{stem}_strobe.png", stem),
        },
    }
    if meshcat is not None:
        payload["replay"] = save_replay(meshcat, out / f"{stem}.html")
        payload["meshcat_url"] = meshcat.web_url()
    payload["metrics_file"] = write_json(out / f"{stem}.json", payload)
    if args.json:
        print_json(payload)
    else:
        m = result.metrics
        print(
            f"IC{args.ic} {args.controller} delta={args.delta} mm: RMS error "
            f"{m['rms_position_error_mm']:.3f} mm / {m['rms_angle_error_deg']:.3f} deg, final "
            f"{m['final_position_error_mm']:.3f} mm / {m['final_angle_error_deg']:.3f} deg, "
            f"settling {m['settling_time_after_move_s']:.2f} s after the move, max cone ratio "
            f"{m['max_cone_ratio']:.3f}, slip {m['slip_mm']} mm, grasp kept {m['grasp_kept']}, "
            f"real-time factor {m['real_time_factor']:.2f}"
        )
    if meshcat is not None:
        keep_meshcat_alive(meshcat, hold=not args.no_hold)
    return 0


def run_figures_command(args) -> int:
    from sims.hand_closed_loop import run_figures

    summary = run_figures(
        args.out,
        duration=args.duration,
        controllers=tuple(args.controllers),
        synthesis=_synthesis(args),
    )
    if args.json:
        print_json(summary)
    else:
        for name, path in summary["figures"].items():
            print(f"{name}: {path}")
        for name, why in summary["skipped_controllers"].items():
            print(f"skipped {name}: {why}", file=sys.stderr)
    return 0


def run_montecarlo_command(args) -> int:
    from sims.hand_closed_loop import controller_gain
    from sims.hand_montecarlo import run_monte_carlo

    synthesis = _synthesis(args)
    gains = {name: controller_gain(name, args.out, synthesis)[0] for name in args.controllers}
    report = run_monte_carlo(
        args.runs,
        gains,
        seed=args.seed,
        duration=args.duration,
        workers=args.workers,
        scheduler=args.scheduler,
    )
    path = write_json(output_dir(args.out, "hand") / "montecarlo.json", report)
    if args.json:
        print_json(report)
    else:
        for name, s in report["summary"].items():
            print(
                f"{name}: success {s['success_rate']:.0%} of {s['runs']} runs, grasp kept "
                f"{s['grasp_kept_rate']:.0%}, median RMS error {s['median_rms_position_error_mm']:.2f} mm"
            )
        print(f"written {path}", file=sys.stderr)
    return 0


def _synthesis(args):
    """The synthesis configuration: the paper's D-region unless --r / --mu change it."""
    if args.r is None and args.mu is None:
        return None
    import dataclasses

    from synthesis.controllers import SynthesisConfig
    from synthesis.dregion import DRegion

    config = SynthesisConfig()
    if args.r is not None:
        config = dataclasses.replace(config, region=dataclasses.replace(config.region, r=args.r))
    if args.mu is not None:
        config = dataclasses.replace(config, mu=args.mu)
    DRegion(config.region.alpha, config.region.theta_deg, config.region.r)  # validates
    return config


def _add_synthesis_args(parser):
    parser.add_argument(
        "--r", type=float, default=None, help="D-region disk radius of the synthesis (paper: 7)"
    )
    parser.add_argument(
        "--mu", type=float, default=None, help="normalisation bound mu of the synthesis (1)"
    )


def _positive(kind):
    def parse(text):
        value = kind(text)
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(text)
        return value

    parse.__name__ = f"positive {kind.__name__}"
    return parse


def _add_sim(subparsers, help_text):
    parser = subparsers.add_parser("sim", help=help_text, description=help_text)
    add_output_args(parser)
    _add_synthesis_args(parser)
    parser.add_argument("--ic", type=int, choices=(1, 2), default=1, help="initial condition (1)")
    parser.add_argument(
        "--controller",
        choices=CONTROLLER_CHOICES,
        default="feas",
        help="gain (feas: C^Xi_feas; opt is infeasible at the paper's region, docs/synthesis.md)",
    )
    parser.add_argument(
        "--delta", type=float, default=0.0, help="true contact-2 offset in mm, in [-4, 5] (0)"
    )
    parser.add_argument("--duration", type=_positive(float), default=6.0, help="seconds (6)")
    add_meshcat_args(parser, "live view and replay HTML")
    parser.set_defaults(run=run_sim)


def _add_figures(subparsers, help_text):
    parser = subparsers.add_parser("figures", help=help_text, description=help_text)
    add_output_args(parser)
    _add_synthesis_args(parser)
    parser.add_argument("--duration", type=_positive(float), default=6.0, help="seconds (6)")
    parser.add_argument(
        "--controllers",
        nargs="+",
        choices=CONTROLLER_CHOICES,
        default=list(CONTROLLER_CHOICES),
        help="controllers to draw (delta feas opt nominal)",
    )
    parser.set_defaults(run=run_figures_command)


def _add_montecarlo(subparsers, help_text):
    parser = subparsers.add_parser("montecarlo", help=help_text, description=help_text)
    add_output_args(parser)
    _add_synthesis_args(parser)
    parser.add_argument(
        "--runs", type=_positive(int), default=20, help="draws of (delta, x_o0) (20)"
    )
    parser.add_argument(
        "--workers", type=_positive(int), default=None, help="processes (default: one per core)"
    )
    parser.add_argument(
        "--scheduler", default=None, help="Dask scheduler ADDRESS (e.g. tcp://host:8786)"
    )
    parser.add_argument("--seed", type=int, default=0, help="campaign seed (0)")
    parser.add_argument("--duration", type=_positive(float), default=4.0, help="seconds (4)")
    parser.add_argument(
        "--controllers",
        nargs="+",
        choices=CONTROLLER_CHOICES,
        default=["delta", "feas"],
        help="controllers to compare (delta feas; opt is infeasible at the paper's region)",
    )
    parser.set_defaults(run=run_montecarlo_command)


CLOSED_LOOP_SUBCOMMANDS = {
    "sim": (_add_sim, "closed-loop contact simulation of one controller (paper Sec. IV-D)"),
    "figures": (
        _add_figures,
        "closed-loop figures: tracking, stroboscopic view, poles (Figs. 2-6)",
    ),
    "montecarlo": (_add_montecarlo, "Monte Carlo over delta and initial grasps: success rates"),
}


def build_parser_for_tests(argv):
    """Parses ``rdex hand <argv>`` with the closed-loop subcommands only (for tests)."""
    import argparse

    parser = argparse.ArgumentParser(prog="rdex hand")
    commands = parser.add_subparsers(dest="subcommand", required=True)
    for add, help_text in CLOSED_LOOP_SUBCOMMANDS.values():
        add(commands, help_text)
    return parser.parse_args(argv)
