"""``rdex arm-hand``: Baxter carrying the two-finger hand (schema ``ArmHandParams``, ``study.py``)."""

from __future__ import annotations

from robust_dexterity.sims.arm_hand.study import (
    BASE_COMPENSATIONS,
    HAND_CONTROLLERS,
    HAND_GAINS,
    ArmHandParams,
    format_summary,
    run_arm_hand,
)
from robust_dexterity.sims.command import Command, add_flag, run_study_command
from robust_dexterity.sims.common import to_jsonable
from robust_dexterity.synthesis.viability import DISTURBANCES


def register(parser) -> None:
    add_flag(parser, "--duration", "duration", type=float, help="simulated seconds (6)")
    parser.add_argument(
        "--no-baseline", action="store_true", help="skip the arm-still baseline run"
    )
    add_flag(
        parser,
        "--controller",
        "controllers",
        choices=HAND_CONTROLLERS,
        to_params=lambda name: [name],
        help="run only this hand controller: the paper's state feedback or the stand-in PID "
        "(default: both, as ArmHandParams.controllers)",
    )
    add_flag(
        parser,
        "--gain",
        "hand.gain",
        choices=HAND_GAINS,
        help="gain of the scenario controller (feas; synthesized gains are cached under --out)",
    )
    add_flag(
        parser,
        "--base-compensation",
        "hand.base_compensation",
        choices=BASE_COMPENSATIONS,
        help="what the scenario controller is told of the moving wrist: the arm's acceleration "
        "a + w (commanded, default) or nothing beyond gravity (none: the fixed-base design)",
    )
    add_flag(
        parser,
        "--disturbance",
        "arm.disturbance.kind",
        choices=DISTURBANCES,
        help="the arm's acceleration disturbance (sign: the velocity-sign adversary, default)",
    )
    add_flag(
        parser, "--seed", "arm.disturbance.seed", type=int, help="seed of --disturbance random"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    typed = {}

    def study(params, ctx):
        typed["result"] = run_arm_hand(
            params,
            ctx.out,
            ctx.meshcat,
            baseline=not args.no_baseline,
            progress=not args.no_progress,
            gain_dir=ctx.root,
        )
        # The command's tail adds the file's path to the printed JSON: it gets the plain dict.
        return to_jsonable(typed["result"])

    def text(_payload: dict) -> str:
        result = typed["result"]
        return "\n".join([format_summary(result), *(f"figure: {f}" for f in result.figures)])

    return run_study_command(
        args,
        study,
        folder="arm_hand",
        json_name="arm_hand.json",
        file_key="metrics_file",
        text=text,
    )


COMMAND = Command(
    help="Baxter carrying the two-finger hand: both guarantees at once",
    description=__doc__.splitlines()[0],
    schema=ArmHandParams,
    register=register,
    run=run,
    meshcat="show the run live; save a replay HTML",
    uses_gains=True,
)
