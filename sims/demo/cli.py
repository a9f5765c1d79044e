"""``rdex demo``: every study of both sources, end to end, into ``--out`` with ``report.html``.

With no flags it runs on the embedded defaults (equal to ``sims/configs/demo.yaml``): the
scenario-LMI synthesis (reusing cached gains), the hand model and closed-loop simulations, the
robust viability studies (single joint, Baxter in joint and Cartesian space), the torque-limited
kernels and Baxter carrying the hand; see ``sims/demo.py``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pydrake.geometry import Meshcat
from robust_dexterity.sims.common import (
    add_meshcat_args,
    add_output_args,
    keep_meshcat_alive,
    print_json,
    start_meshcat,
)
from robust_dexterity.sims.demo.study import STAGES, load_config, run_demo


def _run(args) -> int:

    config = load_config(args.config)
    if args.stages:
        unknown = [s for s in args.stages if s not in STAGES]
        if unknown:
            raise ValueError(f"--stages {unknown} unknown; valid: {', '.join(STAGES)}")
        config.stages = list(args.stages)
    if args.meshcat:
        meshcat = start_meshcat()
    else:
        # Replays need a Meshcat to record into; without --meshcat nobody is told its URL.

        meshcat = Meshcat()
    result = run_demo(Path(args.out), config, quick=args.quick, meshcat=meshcat)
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


def register(subparsers, name: str, help_text: str) -> argparse.ArgumentParser:

    parser = subparsers.add_parser(name, help=help_text, description=__doc__.splitlines()[0])
    add_output_args(parser)
    parser.add_argument(
        "--config", type=Path, default=None, help="DemoConfig as YAML (see sims/configs/demo.yaml)"
    )
    add_meshcat_args(parser, "live Meshcat; kept up until Ctrl-C at the end")
    parser.add_argument(
        "--quick", action="store_true", help="shorter simulations and samples (for tests)"
    )
    parser.add_argument(
        "--stages", nargs="+", default=None, help="run only these stages (default: all)"
    )
    parser.set_defaults(run=_run)
    return parser
