"""``rdex play hand | arm``: the simulations live in Meshcat, driven by sliders (docs/play.md)."""

from __future__ import annotations

import argparse
import sys

from robust_dexterity.sims.common import (
    add_output_args,
    keep_meshcat_alive,
    output_dir,
    print_json,
    save_replay,
    start_meshcat,
)
from robust_dexterity.sims.play.arm import ROBOTS, PlayArmParams, run_play_arm
from robust_dexterity.sims.play.hand import CONTROLLER_CHOICES, PlayHandParams, run_play_hand
from robust_dexterity.synthesis.dregion import DRegion
from robust_dexterity.synthesis.viability import METHODS


def _finish(args, meshcat, result, name: str) -> int:
    payload = {
        "events": result.events,
        "simulated_time_s": result.simulated_time,
        "wall_time_s": result.wall_time,
        "real_time_factor": result.realtime_factor,
    }
    if args.record:
        payload["replay"] = save_replay(meshcat, output_dir(args.out, "play") / f"{name}.html")
    if args.json:
        print_json(payload)
    else:
        for entry in result.events:
            print(entry)
        print(
            f"simulated {result.simulated_time:.2f} s in {result.wall_time:.2f} s "
            f"(real-time factor {result.realtime_factor:.2f})"
        )
    # A bounded run (--duration) is for tests and scripts: it does not hold the server.
    keep_meshcat_alive(meshcat, hold=args.duration is None and not args.no_hold)
    return 0


def run_hand(args) -> int:
    params = PlayHandParams(
        ic=args.ic,
        delta_mm=args.delta,
        controller=args.controller,
        region=DRegion(alpha=args.alpha, theta_deg=args.theta, r=args.r),
        duration=args.duration,
        realtime_rate=args.realtime_rate,
        record=args.record,
    )
    meshcat = start_meshcat()
    print(f"open {meshcat.web_url()} and move the sliders; Ctrl-C stops", file=sys.stderr)
    return _finish(args, meshcat, run_play_hand(params, meshcat), "play_hand")


def run_arm(args) -> int:
    params = PlayArmParams(
        robot=args.robot,
        method=args.method,
        level=args.level,
        duration=args.duration,
        realtime_rate=args.realtime_rate,
        record=args.record,
    )
    meshcat = start_meshcat()
    print(f"open {meshcat.web_url()} and move the sliders; Ctrl-C stops", file=sys.stderr)
    return _finish(args, meshcat, run_play_arm(params, meshcat), "play_arm")


def _common(parser) -> None:
    parser.add_argument(
        "--meshcat",
        action="store_true",
        help="accepted for symmetry with the other commands: play always serves Meshcat",
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        help="simulated seconds, then exit (default: until Ctrl-C)",
    )
    parser.add_argument(
        "--realtime-rate", type=float, default=1.0, help="target real-time rate (0: unpaced)"
    )
    parser.add_argument("--record", action="store_true", help="save a replay HTML under --out/play")
    parser.add_argument("--no-hold", action="store_true", help="exit at the end instead of serving")
    add_output_args(parser)


def register(subparsers, name: str, help_text: str) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(name, help=help_text, description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="play_command", metavar="SUBCOMMAND", required=True)
    hand = sub.add_parser("hand", help="the hand-object contact simulation with sliders")
    hand.add_argument("--ic", type=int, default=1, help="initial condition 1 or 2 (Sec. IV-D)")
    hand.add_argument("--delta", type=float, default=0.0, help="initial true contact offset (mm)")
    hand.add_argument(
        "--controller", choices=CONTROLLER_CHOICES, default="nominal", help="gain at start"
    )
    hand.add_argument("--alpha", type=float, default=0.5, help="initial D-region alpha (1/s)")
    hand.add_argument("--r", type=float, default=7.0, help="initial D-region radius (1/s)")
    hand.add_argument("--theta", type=float, default=30.0, help="initial D-region sector (deg)")
    _common(hand)
    hand.set_defaults(run=run_hand)
    arm = sub.add_parser("arm", help="a robot under the robust viability filter with sliders")
    arm.add_argument("--robot", choices=tuple(ROBOTS), default="baxter")
    arm.add_argument("--method", choices=METHODS, default="robust", help="filter at start")
    arm.add_argument("--level", type=float, default=1.0 / 3.0, help="w_max / a_max at start")
    _common(arm)
    arm.set_defaults(run=run_arm)
    return parser
