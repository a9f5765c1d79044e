"""``rdex viability``: the robust viability studies of thesis chapter 2.

* ``joint``: the single joint of Section 2.4.1 (``sims.viability_joint``).
* ``arm-joint``, ``arm-cartesian``: Baxter, Section 2.4.2 (``sims.viability_arm``).
"""

from __future__ import annotations

import sys

from robust_dexterity.sims.common import (
    add_meshcat_args,
    add_output_args,
    keep_meshcat_alive,
    output_dir,
    print_json,
    start_meshcat,
    write_json,
)
from robust_dexterity.sims.viability.arm import (
    PLANTS,
    ArmCartesianParams,
    ArmJointParams,
    DisturbanceParams,
    MultibodyParams,
    run_arm_cartesian,
    run_arm_joint,
)
from robust_dexterity.sims.viability.arm import print_tables as print_arm_tables
from robust_dexterity.sims.viability.campaign import add_campaign_subcommand
from robust_dexterity.sims.viability.joint import STUDY_DISTURBANCES, JointStudyParams, run_study
from robust_dexterity.sims.viability.joint import print_tables as print_joint_tables
from robust_dexterity.synthesis.viability import DISTURBANCES, METHODS


def _add_joint_subcommand(subparsers) -> None:

    joint = subparsers.add_parser(
        "joint",
        help="single joint pushed to q_max under disturbance (Figs. 2.1, 2.4-2.11)",
        description=(
            "One joint (q in [-2, 2] rad, v_max 5 rad/s, a_max 10 rad/s^2, dt 0.1 s) always "
            "takes the largest admissible acceleration toward q_max while a disturbance with "
            "w_max = a_max/3 is added; prints the violation table of each bound method."
        ),
    )
    joint.add_argument(
        "--method", choices=(*METHODS, "all"), default="all", help="bounds to compare (all)"
    )
    joint.add_argument(
        "--disturbance",
        choices=("random", "max", "min", "sign", "all"),
        default="all",
        help="random: uniform in [-w, w]; max/min: +-w; sign: w sign(v); all: random, max, sign",
    )
    joint.add_argument("--steps", type=int, default=100, help="control steps of 0.1 s (100)")
    joint.add_argument("--seed", type=int, default=0, help="seed of the random disturbance (0)")
    joint.add_argument(
        "--w-ratio", type=float, default=1.0 / 3.0, help="w_max / a_max (1/3, the largest (2.14))"
    )
    joint.add_argument(
        "--plant",
        choices=("ideal", "multibody", "both"),
        default="both",
        help="ideal q''=a+w, the one-link MultibodyPlant with held torque, or both (default)",
    )
    add_meshcat_args(joint, "show the multibody runs live, save replays")
    joint.add_argument("--no-figures", action="store_true", help="only the tables")
    joint.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_output_args(joint)
    joint.set_defaults(run=_run_joint)


def _run_joint(args) -> int:

    params = JointStudyParams(steps=args.steps, seed=args.seed, w_ratio=args.w_ratio)
    methods = METHODS if args.method == "all" else (args.method,)
    kinds = STUDY_DISTURBANCES if args.disturbance == "all" else (args.disturbance,)
    plants = PLANTS if args.plant == "both" else (args.plant,)
    if args.meshcat and "multibody" not in plants:
        raise ValueError("--meshcat shows the multibody runs: use --plant multibody or both")
    out = output_dir(args.out, "viability_joint")
    meshcat = start_meshcat() if args.meshcat else None
    result = run_study(
        params,
        methods,
        kinds,
        out,
        figures=not args.no_figures,
        progress=not args.no_progress,
        plants=plants,
        meshcat=meshcat,
    )
    result["table_file"] = write_json(out / "single_joint.json", result)
    if args.json:
        print_json(result)
    else:
        print_joint_tables(result)
        for figure in result["figures"]:
            print(f"figure: {figure}")
        for replay in result["replays"]:
            print(f"replay: {replay}")
        print(f"table: {result['table_file']}")
    if meshcat is not None:
        keep_meshcat_alive(meshcat, hold=not args.no_hold)
    return 0


def register(subparsers, name: str, help_text: str) -> None:
    parser = subparsers.add_parser(name, help=help_text, description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="viability_command", metavar="STUDY", required=True)
    _add_joint_subcommand(commands)
    # Baxter studies (arm-joint, arm-cartesian) live with their simulations.

    add_arm_subcommands(commands)
    add_campaign_subcommand(commands)


if __name__ == "__main__":  # pragma: no cover
    sys.exit("run through `rdex viability ...`")


def _add_common_arguments(parser) -> None:

    parser.add_argument(
        "--method", choices=(*METHODS, "all"), default="all", help="bounds to compare (all)"
    )
    parser.add_argument(
        "--disturbance",
        choices=DISTURBANCES,
        default="sign",
        help="random: uniform in [-w, w]; max/min: +-w; sign: w sign(v) (default)",
    )
    parser.add_argument(
        "--plant",
        choices=(*PLANTS, "both"),
        default="both",
        help="ideal q''=a+w, the Baxter MultibodyPlant, or both (default)",
    )
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds")
    parser.add_argument(
        "--w-ratio", type=float, default=1.0 / 3.0, help="w_max / a_max per joint (1/3)"
    )
    parser.add_argument(
        "--injected-fraction",
        type=float,
        default=1.0,
        help="inject only this fraction of the filter's w_max (margin for model error; 1)",
    )
    parser.add_argument(
        "--plant-time-step",
        type=float,
        default=1e-3,
        help="multibody plant time step, 0 for a continuous plant (1e-3 s)",
    )
    parser.add_argument(
        "--torque-period",
        type=float,
        default=None,
        help="recompute the inverse-dynamics torque at this period (default: held over dt)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the random disturbance")
    add_meshcat_args(parser, "show the multibody runs live")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_output_args(parser)


def _params_from_args(kind: str, args):
    disturbance = DisturbanceParams(
        kind=args.disturbance,
        ratio=args.w_ratio,
        seed=args.seed,
        injected_fraction=args.injected_fraction,
    )
    multibody = MultibodyParams(time_step=args.plant_time_step, torque_period=args.torque_period)
    cls = ArmJointParams if kind == "joint" else ArmCartesianParams
    params = cls(disturbance=disturbance, multibody=multibody)
    if args.duration is not None:
        params.duration = args.duration
        cls.__post_init__(params)
    return params


def _cli_run(kind: str, args) -> int:

    params = _params_from_args(kind, args)
    methods = METHODS if args.method == "all" else (args.method,)
    plants = PLANTS if args.plant == "both" else (args.plant,)
    out = output_dir(args.out, "viability_arm")  # the same folder as `rdex demo`
    meshcat = start_meshcat() if args.meshcat else None
    if meshcat is not None and "multibody" not in plants:
        print("--meshcat shows the multibody runs; add --plant multibody or both", file=sys.stderr)
    runner = run_arm_joint if kind == "joint" else run_arm_cartesian
    result = runner(params, methods, plants, out, meshcat, progress=not args.no_progress)
    result["table_file"] = write_json(out / f"{result['name']}.json", result)
    if args.json:
        print_json(result)
    else:
        print_arm_tables(result)
        for figure in result["figures"]:
            print(f"figure: {figure}")
    if meshcat is not None:
        keep_meshcat_alive(meshcat, hold=not args.no_hold)
    return 0


def add_arm_subcommands(subparsers) -> None:
    """Adds ``arm-joint`` and ``arm-cartesian`` to the ``rdex viability`` subcommands."""
    joint = subparsers.add_parser(
        "arm-joint",
        help="Baxter joint space: PD to 0.5 rad beyond joint 0's limit (Figs. 2.12-2.23)",
    )
    _add_common_arguments(joint)
    joint.set_defaults(run=lambda args: _cli_run("joint", args))
    cartesian = subparsers.add_parser(
        "arm-cartesian",
        help="Baxter Cartesian: task-space QP (2.56) to an unreachable target (Figs. 2.24-2.32)",
    )
    _add_common_arguments(cartesian)
    cartesian.set_defaults(run=lambda args: _cli_run("cartesian", args))
