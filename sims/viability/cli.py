"""``rdex viability joint | arm-joint | arm-cartesian``: the robust viability studies of thesis
chapter 2.

* ``joint``: the single joint of Section 2.4.1 (schema ``JointStudyParams``, ``joint.py``).
* ``arm-joint``, ``arm-cartesian``: Baxter, Section 2.4.2 (schemas ``ArmJointParams``,
  ``ArmCartesianParams``, ``arm.py``).
"""

from __future__ import annotations

import io
import sys

from robust_dexterity.sims.command import Command, add_flag, run_study_command
from robust_dexterity.sims.common import to_jsonable
from robust_dexterity.sims.viability.arm import ArmCartesianParams, ArmJointParams
from robust_dexterity.sims.viability.arm_study import print_tables as print_arm_tables
from robust_dexterity.sims.viability.arm_study import run_arm_cartesian, run_arm_joint
from robust_dexterity.sims.viability.campaign import CAMPAIGN_COMMAND
from robust_dexterity.sims.viability.joint import STUDY_DISTURBANCES, JointStudyParams, run_study
from robust_dexterity.sims.viability.joint import print_tables as print_joint_tables
from robust_dexterity.sims.viability.plant import PLANTS
from robust_dexterity.sims.viability.robot import ROBOT_COMMAND
from robust_dexterity.synthesis.viability import DISTURBANCES, METHODS


class _Typed:
    """Keeps a study's typed result for the text summary; the command's tail (which adds the
    JSON file's path to the printed payload) gets the plain dict, ``to_jsonable(result)``."""

    def __init__(self, print_tables):
        self.print_tables = print_tables
        self.result = None

    def study(self, run):
        def study(params, ctx):
            self.result = run(params, ctx)
            return to_jsonable(self.result)

        return study

    def text(self, payload: dict) -> str:
        tables = io.StringIO()
        self.print_tables(self.result, file=tables)
        lines = [tables.getvalue().rstrip("\n")]
        lines += [f"figure: {f}" for f in payload["figures"]]
        lines += [f"replay: {r}" for r in payload.get("replays", [])]
        lines.append(f"table: {payload['table_file']}")
        return "\n".join(lines)


def _register_joint(parser) -> None:
    parser.add_argument(
        "--method", choices=(*METHODS, "all"), default="all", help="bounds to compare (all)"
    )
    parser.add_argument(
        "--disturbance",
        choices=("random", "max", "min", "sign", "all"),
        default="all",
        help="random: uniform in [-w, w]; max/min: +-w; sign: w sign(v); all: random, max, sign",
    )
    add_flag(parser, "--steps", "steps", type=int, help="control steps of 0.1 s (100)")
    add_flag(parser, "--seed", "seed", type=int, help="seed of the random disturbance (0)")
    add_flag(
        parser, "--w-ratio", "w_ratio", type=float, help="w_max / a_max (1/3, the largest (2.14))"
    )
    parser.add_argument(
        "--plant",
        choices=("ideal", "multibody", "both"),
        default="both",
        help="ideal q''=a+w, the one-link MultibodyPlant with held torque, or both (default)",
    )
    parser.add_argument("--no-figures", action="store_true", help="only the tables")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _run_joint(args) -> int:
    methods = METHODS if args.method == "all" else (args.method,)
    kinds = STUDY_DISTURBANCES if args.disturbance == "all" else (args.disturbance,)
    plants = PLANTS if args.plant == "both" else (args.plant,)
    if args.meshcat and "multibody" not in plants:
        raise ValueError("--meshcat shows the multibody runs: use --plant multibody or both")

    typed = _Typed(print_joint_tables)

    def study(params, ctx):
        return run_study(
            params,
            methods,
            kinds,
            ctx.out,
            figures=not args.no_figures,
            progress=not args.no_progress,
            plants=plants,
            meshcat=ctx.meshcat,
        )

    return run_study_command(
        args,
        typed.study(study),
        folder="viability_joint",
        json_name="single_joint.json",
        file_key="table_file",
        text=typed.text,
    )


def _register_arm(parser) -> None:
    parser.add_argument(
        "--method", choices=(*METHODS, "all"), default="all", help="bounds to compare (all)"
    )
    add_flag(
        parser,
        "--disturbance",
        "disturbance.kind",
        choices=DISTURBANCES,
        help="random: uniform in [-w, w]; max/min: +-w; sign: w sign(v) (default)",
    )
    parser.add_argument(
        "--plant",
        choices=(*PLANTS, "both"),
        default="both",
        help="ideal q''=a+w, the Baxter MultibodyPlant, or both (default)",
    )
    add_flag(parser, "--duration", "duration", type=float, help="simulated seconds (4)")
    add_flag(
        parser, "--w-ratio", "disturbance.ratio", type=float, help="w_max / a_max per joint (1/3)"
    )
    add_flag(
        parser,
        "--injected-fraction",
        "disturbance.injected_fraction",
        type=float,
        help="inject only this fraction of the filter's w_max (margin for model error; 1)",
    )
    add_flag(
        parser,
        "--plant-time-step",
        "multibody.plant.time_step",
        type=float,
        help="multibody plant time step, 0 for a continuous plant (1e-3 s)",
    )
    add_flag(
        parser,
        "--torque-period",
        "multibody.torque_period",
        type=float,
        help="recompute the inverse-dynamics torque at this period (default: held over dt)",
    )
    add_flag(parser, "--seed", "disturbance.seed", type=int, help="seed of the random disturbance")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _run_arm(kind: str):
    runner = run_arm_joint if kind == "joint" else run_arm_cartesian

    def run(args) -> int:
        methods = METHODS if args.method == "all" else (args.method,)
        plants = PLANTS if args.plant == "both" else (args.plant,)
        if args.meshcat and "multibody" not in plants:
            raise ValueError("--meshcat shows the multibody runs: use --plant multibody or both")

        typed = _Typed(print_arm_tables)

        def study(params, ctx):
            return runner(
                params, methods, plants, ctx.out, ctx.meshcat, progress=not args.no_progress
            )

        return run_study_command(
            args,
            typed.study(study),
            folder="viability_arm",  # the same folder as `rdex demo`
            json_name=lambda params, result: f"{result['name']}.json",
            file_key="table_file",
            text=typed.text,
        )

    return run


COMMANDS = {
    "joint": Command(
        help="single joint pushed to q_max under disturbance (Figs. 2.1, 2.4-2.11)",
        description=(
            "One joint (q in [-2, 2] rad, v_max 5 rad/s, a_max 10 rad/s^2, dt 0.1 s) always "
            "takes the largest admissible acceleration toward q_max while a disturbance with "
            "w_max = a_max/3 is added; prints the violation table of each bound method."
        ),
        schema=JointStudyParams,
        register=_register_joint,
        run=_run_joint,
        meshcat="show the multibody runs live, save replays",
    ),
    "arm-joint": Command(
        help="Baxter joint space: PD to 0.5 rad beyond joint 0's limit (Figs. 2.12-2.23)",
        schema=ArmJointParams,
        register=_register_arm,
        run=_run_arm("joint"),
        meshcat="show the multibody runs live, save replays",
    ),
    "arm-cartesian": Command(
        help="Baxter Cartesian: task-space QP (2.56) to an unreachable target (Figs. 2.24-2.32)",
        schema=ArmCartesianParams,
        register=_register_arm,
        run=_run_arm("cartesian"),
        meshcat="show the multibody runs live, save replays",
    ),
    "robot": ROBOT_COMMAND,
    "campaign": CAMPAIGN_COMMAND,
}


if __name__ == "__main__":  # pragma: no cover
    sys.exit("run through `rdex viability ...`")
