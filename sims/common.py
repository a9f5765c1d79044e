"""Shared plumbing of the command-line simulations: output folders, JSON, Meshcat replays."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.geometry import Meshcat

DEFAULT_OUT = Path("out")


def output_dir(root: Path, *parts: str) -> Path:
    """``root/parts...``, created if missing."""
    path = Path(root, *parts)
    path.mkdir(parents=True, exist_ok=True)
    return path


# Metadata of a dataclass field (default None) that to_jsonable leaves out while it is None: the
# optional entries of a study's typed result (a replay only with Meshcat, say):
# ``replay: Path | None = field(default=None, metadata=OMIT_IF_NONE)``.
OMIT_IF_NONE = {"omit_if_none": True}


def to_jsonable(value: Any) -> Any:
    """Numpy arrays, scalars, dataclasses and paths to plain JSON types; NaN and inf stay visible
    as strings rather than becoming invalid JSON."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        # Field by field (not dataclasses.asdict) so that a field marked omit_if_none() (an
        # optional entry of a study's result) is left out while None, as a dict would leave it.
        return {
            f.name: to_jsonable(getattr(value, f.name))
            for f in dataclasses.fields(value)
            if not (f.metadata.get("omit_if_none") and getattr(value, f.name) is None)
        }
    if hasattr(type(value), "__fields__") and not isinstance(value, type):
        # Drake's serializable configs (MultibodyPlantConfig, SimulatorConfig) nested in params.
        return {f.name: to_jsonable(getattr(value, f.name)) for f in type(value).__fields__}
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


def write_text_atomic(path: Path, text: str) -> Path:
    """Writes ``text`` to ``path`` through a temporary file in the same folder and
    ``os.replace``: a reader (or a Ctrl-C) sees the old file or the complete new one, never a
    part."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as file:
            file.write(text)
            file.flush()
            os.fsync(file.fileno())  # on disk before the rename: a crash leaves old or new
        # mkstemp makes the file private (0600); give it the mode a plain write would.
        os.chmod(tmp, path.stat().st_mode & 0o777 if path.exists() else 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def write_json(path: Path, payload: Any) -> Path:
    """``payload`` as JSON at ``path``, atomically (:func:`write_text_atomic`)."""
    return write_text_atomic(Path(path), json.dumps(to_jsonable(payload), indent=2) + "\n")


def pyplot():
    """``matplotlib.pyplot``, imported on first use (matplotlib is a heavy optional import).

    The backend is the user's: no ``matplotlib.use`` here (the Makefile, CI and the tests set
    ``MPLBACKEND=Agg``; matplotlib picks a non-interactive backend itself without a display)."""
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path, *, dpi: int = 120) -> Path:
    """Saves ``fig`` at ``path`` (folder created) and closes it; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path


def start_meshcat():
    """A Drake Meshcat server; prints its URL so a user can open it in a browser."""

    meshcat = Meshcat()
    print(f"Meshcat is live at {meshcat.web_url()}", file=sys.stderr, flush=True)
    return meshcat


def save_replay(meshcat, path: Path) -> Path:
    """Writes Meshcat's self-contained replay HTML (renders offline, no network)."""
    path = Path(path)
    write_text_atomic(path, meshcat.StaticHtml())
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
