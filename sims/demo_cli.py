"""``rdex demo``: every study that is ready, with its figures and tables under ``--out``.

For now: the robust viability studies of thesis chapter 2 (the single joint, then Baxter in joint
and Cartesian space when ``sims.viability_arm`` is present).
"""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path


def _single_joint(out: Path) -> dict:
    from sims.common import output_dir, write_json
    from sims.viability_joint import print_tables, run_study

    folder = output_dir(out, "viability_joint")
    result = run_study(out_dir=folder, progress=True)
    result["table_file"] = write_json(folder / "single_joint.json", result)
    print_tables(result)
    return result


def _baxter(out: Path) -> dict | None:
    if importlib.util.find_spec("sims.viability_arm") is None:
        print("Baxter studies: sims.viability_arm is not available yet, skipped", file=sys.stderr)
        return None
    from sims.common import output_dir, write_json
    from sims.viability_arm import print_tables, run_all

    folder = output_dir(out, "viability_arm")
    results = run_all(folder)
    for name, result in results.items():
        result["table_file"] = write_json(folder / f"{name}.json", result)
        print_tables(result)
    return results


def _run(args) -> int:
    out = Path(args.out)
    start = time.perf_counter()
    figures: list[Path] = []
    joint = _single_joint(out)
    figures += joint["figures"]
    arm = _baxter(out)
    for result in (arm or {}).values():
        figures += result.get("figures", [])
    print(f"\n{len(figures)} figures and the tables (JSON) are under {out.resolve()}:")
    for figure in figures:
        print(f"  {figure}")
    print(f"demo finished in {time.perf_counter() - start:.0f} s")
    return 0


def register(subparsers, name: str, help_text: str) -> None:
    from sims.common import add_output_args

    parser = subparsers.add_parser(name, help=help_text, description=__doc__.splitlines()[0])
    add_output_args(parser, json_flag=False)
    parser.set_defaults(run=_run)
