"""``rdex arm-hand``: Baxter carrying the two-finger hand (``sims/arm_hand.py``)."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from robust_dexterity.sims.arm_hand.study import (
    BASE_COMPENSATIONS,
    HAND_CONTROLLERS,
    ArmHandParams,
    format_summary,
    run_arm_hand,
)
from robust_dexterity.sims.common import (
    add_meshcat_args,
    add_output_args,
    keep_meshcat_alive,
    output_dir,
    print_json,
    start_meshcat,
    write_json,
)
from robust_dexterity.sims.config import load_typed
from robust_dexterity.synthesis.viability import DISTURBANCES


def load_params(path: Path | None):
    """``ArmHandParams`` from a YAML file (schema: the dataclass), or the embedded defaults."""

    if path is None:
        return ArmHandParams()

    return load_typed(Path(path), ArmHandParams)


def run(args) -> int:

    params = load_params(args.config)
    if args.duration is not None:
        if not args.duration > 0.0:
            raise ValueError(f"--duration {args.duration} must be > 0 (s)")
        params.duration = args.duration
    out = output_dir(args.out, "arm_hand")
    meshcat = start_meshcat() if args.meshcat else None
    if args.controller is not None:
        params.controllers = [args.controller]
    if args.gain is not None:
        params.hand.gain = args.gain
    if args.base_compensation is not None:
        params.hand.base_compensation = args.base_compensation
    params.hand.__post_init__()
    if args.disturbance is not None or args.seed is not None:
        disturbance = params.arm.disturbance
        params.arm.disturbance = dataclasses.replace(
            disturbance,
            kind=disturbance.kind if args.disturbance is None else args.disturbance,
            seed=disturbance.seed if args.seed is None else args.seed,
        )
    result = run_arm_hand(
        params, out, meshcat, baseline=not args.no_baseline, gain_dir=Path(args.out)
    )
    result["metrics_file"] = write_json(out / "arm_hand.json", result)
    if args.json:
        print_json(result)
    else:
        print(format_summary(result))
        for figure in result["figures"]:
            print(f"figure: {figure}")
    if meshcat is not None:
        keep_meshcat_alive(meshcat, hold=not args.no_hold)
    return 0


def register(subparsers, name: str, help_text: str) -> argparse.ArgumentParser:

    parser = subparsers.add_parser(name, help=help_text, description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds (6)")
    parser.add_argument("--config", type=Path, default=None, help="ArmHandParams as YAML")
    add_meshcat_args(parser, "show the run live; save a replay HTML")
    parser.add_argument(
        "--no-baseline", action="store_true", help="skip the arm-still baseline run"
    )
    parser.add_argument(
        "--controller",
        choices=HAND_CONTROLLERS,
        default=None,
        help="run only this hand controller: the paper's state feedback or the stand-in PID "
        "(default: both, as ArmHandParams.controllers)",
    )
    parser.add_argument(
        "--gain",
        choices=("opt", "feas", "delta", "nominal"),
        default=None,
        help="gain of the scenario controller (feas; synthesized gains are cached under --out)",
    )
    parser.add_argument(
        "--base-compensation",
        choices=BASE_COMPENSATIONS,
        default=None,
        help="what the scenario controller is told of the moving wrist: the arm's acceleration "
        "a + w (commanded, default) or nothing beyond gravity (none: the fixed-base design)",
    )
    parser.add_argument(
        "--disturbance",
        choices=DISTURBANCES,
        default=None,
        help="the arm's acceleration disturbance (sign: the velocity-sign adversary, default)",
    )
    parser.add_argument("--seed", type=int, default=None, help="seed of --disturbance random")
    add_output_args(parser)
    parser.set_defaults(run=run)
    return parser
