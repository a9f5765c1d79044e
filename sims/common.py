"""Shared plumbing of the command-line simulations: output folders, JSON, Meshcat replays."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.geometry import Meshcat

DEFAULT_OUT = Path("out")


def add_output_args(parser: argparse.ArgumentParser, *, json_flag: bool = True) -> None:
    """``--out DIR`` (every command) and ``--json`` (commands that report numbers)."""
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        help="folder for figures, tables and replays (default: out/)",
    )
    if json_flag:
        parser.add_argument(
            "--json", action="store_true", help="print the results as JSON on stdout"
        )


def output_dir(root: Path, *parts: str) -> Path:
    """``root/parts...``, created if missing."""
    path = Path(root, *parts)
    path.mkdir(parents=True, exist_ok=True)
    return path


def to_jsonable(value: Any) -> Any:
    """Numpy arrays, scalars, dataclasses and paths to plain JSON types; NaN and inf stay visible
    as strings rather than becoming invalid JSON."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return to_jsonable(dataclasses.asdict(value))
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return to_jsonable(value.item())
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def print_json(payload: Any) -> None:
    json.dump(to_jsonable(payload), sys.stdout, indent=2)
    sys.stdout.write("\n")


def write_json(path: Path, payload: Any) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_jsonable(payload), indent=2) + "\n")
    return path


def start_meshcat():
    """A Drake Meshcat server; prints its URL so a user can open it in a browser."""

    meshcat = Meshcat()
    print(f"Meshcat is live at {meshcat.web_url()}", file=sys.stderr, flush=True)
    return meshcat


def save_replay(meshcat, path: Path) -> Path:
    """Writes Meshcat's self-contained replay HTML (renders offline, no network)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(meshcat.StaticHtml())
    size_mb = path.stat().st_size / 1e6
    print(f"replay written to {path} ({size_mb:.1f} MB)", file=sys.stderr, flush=True)
    return path


def keep_meshcat_alive(meshcat, *, hold: bool = True) -> None:
    """Keeps the server (and so the browser view) up until Ctrl-C."""
    if not hold:
        return
    print(f"serving {meshcat.web_url()} until Ctrl-C", file=sys.stderr, flush=True)
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        print("stopped", file=sys.stderr)


def bench_main(description: str, run, print_report, argv=None, *, quick_help: str) -> int:
    """The command line every ``sims/bench_*.py`` with a ``--quick`` run shares."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--quick", action="store_true", help=quick_help)
    parser.add_argument("--json", action="store_true", help="print the numbers as JSON")
    args = parser.parse_args(argv)
    results = run(quick=args.quick)
    if args.json:
        print_json(results)
    else:
        print_report(results)
    return 0


def add_meshcat_args(parser: argparse.ArgumentParser, meshcat_help: str) -> None:
    """``--meshcat`` (live view, replay HTML saved next to the figures) and ``--no-hold``."""
    parser.add_argument("--meshcat", action="store_true", help=meshcat_help)
    parser.add_argument(
        "--no-hold",
        action="store_true",
        help="with --meshcat: exit at the end instead of serving until Ctrl-C",
    )
