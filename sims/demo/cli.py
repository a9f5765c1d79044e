"""``rdex demo``: every study of both sources, end to end, into ``--out`` with ``report.html``.

With no flags it runs on the embedded defaults (equal to ``sims/demo/configs/demo.yaml``): the
scenario-LMI synthesis (reusing cached gains), the hand model and closed-loop simulations, the
robust viability studies (single joint, Baxter in joint and Cartesian space), the torque-limited
kernels and Baxter carrying the hand; see ``sims/demo/study.py``. Its schema is ``DemoConfig``.
"""

from __future__ import annotations

import sys
from pathlib import Path

from pydrake.geometry import Meshcat
from robust_dexterity.sims.command import Command, add_flag
from robust_dexterity.sims.common import keep_meshcat_alive, print_json, start_meshcat
from robust_dexterity.sims.demo.study import STAGES, DemoConfig, run_demo


def register(parser) -> None:
    parser.add_argument(
        "--quick", action="store_true", help="shorter simulations and samples (for tests)"
    )
    add_flag(
        parser,
        "--stages",
        "stages",
        nargs="+",
        metavar="STAGE",
        help=f"run only these stages (default: all): {' '.join(STAGES)}",
    )


def run(args) -> int:
    if args.meshcat:
        meshcat = start_meshcat()
    else:
        # Replays need a Meshcat to record into; without --meshcat nobody is told its URL.
        meshcat = Meshcat()
    result = run_demo(Path(args.out), args.params, quick=args.quick, meshcat=meshcat)
    lines = [
        f"{o.name:<18} {o.status:<14} {o.seconds:7.1f} s  {o.message}" for o in result.outcomes
    ]
    print("\n".join(lines), file=sys.stderr)
    print(f"report: {result.report.resolve()}", file=sys.stderr)
    print(f"demo finished in {result.seconds:.0f} s", file=sys.stderr)
    if args.json:
        print_json(
            {
                "report": result.report,
                "seconds": result.seconds,
                "stages": {
                    o.name: {"status": o.status, "seconds": o.seconds} for o in result.outcomes
                },
            }
        )
    if args.meshcat:
        keep_meshcat_alive(meshcat, hold=not args.no_hold)
    if result.failed:
        print(f"rdex demo: failed stages: {', '.join(result.failed)}", file=sys.stderr)
    return result.exit_status


COMMAND = Command(
    help="run every study and write its figures and tables under --out",
    description=__doc__.splitlines()[0],
    schema=DemoConfig,
    register=register,
    run=run,
    meshcat="live Meshcat; kept up until Ctrl-C at the end",
    uses_gains=True,
)
