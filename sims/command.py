"""One shape for every ``rdex`` command: a params dataclass, ``register(parser)`` and ``run(args)``.

A command is a :class:`Command`: its schema (the study's params dataclass), ``register(parser)``
adding its convenience flags and run options, and ``run(args) -> int``. ``sims/cli.py`` adds the
shared flags to every command once (:func:`add_shared_flags`) and loads ``args.params`` before
``run`` is called: defaults -> ``--config FILE.yaml`` -> each ``--set 'yaml'`` -> the convenience
flags (:func:`add_flag` writes into that overlay), validated once, so a bad value of any layer is
rejected before any work, in one line naming the file and line, the ``--set`` or the flag.
:func:`run_study_command` is the tail every command shares: out folder, Meshcat, the study,
the JSON file, JSON or text on stdout, replay, hold.

(Kept apart from ``sims/cli.py``, which imports each group lazily: the groups import this
module, so neither imports the other and the import graph has no circle.)
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from robust_dexterity.sims.common import (
    DEFAULT_OUT,
    keep_meshcat_alive,
    print_json,
    save_replay,
    start_meshcat,
    write_json,
)
from robust_dexterity.sims.config import load_params

# argparse dest prefix of the convenience flags that write into the params overlay.
_FLAG_PREFIX = "params:"


@dataclass
class Command:
    """One ``rdex`` (sub)command."""

    help: str
    schema: type  # the params dataclass: --config and --set are read against it
    register: Callable[[argparse.ArgumentParser], None]  # convenience flags, run options
    run: Callable[[argparse.Namespace], int]  # reads args.params (validated), args.out, ...
    # Help of --meshcat; None: the command has no 3-D view and --meshcat is an error.
    meshcat: str | None = None
    uses_gains: bool = False  # reads/writes the gain cache <out>/gains/
    description: str | None = None


@dataclass
class StudyContext:
    """What a study call gets from the runner."""

    out: Path  # the study's output folder (created, writable)
    root: Path  # --out itself (the gain cache lives in root/gains)
    meshcat: object | None  # a live Meshcat with --meshcat, else None
    args: argparse.Namespace = field(repr=False, default=None)


def add_flag(parser, flag: str, path: str, *, to_params: Callable | None = None, **kwargs) -> None:
    """A convenience flag that writes its value into the params at the dotted ``path`` before
    validation (``to_params`` converts it first, e.g. one choice -> a one-item list). An error of
    that value names the flag and the value as typed."""
    kwargs.setdefault("default", None)
    if "choices" not in kwargs:
        kwargs.setdefault("metavar", flag.lstrip("-").upper().replace("-", "_"))
    parser.add_argument(flag, dest=f"{_FLAG_PREFIX}{path}", **kwargs)
    specs = parser.get_default("_flag_specs")
    if specs is None:
        specs = {}
        parser.set_defaults(_flag_specs=specs)
    specs[path] = (flag, to_params)


def add_campaign_flags(parser) -> None:
    """``--workers``, ``--scheduler``, ``--seed``: the flags of every campaign on the process pool
    or a Dask cluster (params fields ``workers``, ``scheduler``, ``seed``)."""
    add_flag(parser, "--workers", "workers", type=int, help="processes (default: one per core)")
    add_flag(
        parser,
        "--scheduler",
        "scheduler",
        metavar="ADDRESS",
        help="Dask scheduler ADDRESS (e.g. tcp://host:8786)",
    )
    add_flag(parser, "--seed", "seed", type=int, help="campaign seed (0)")


def add_shared_flags(parser: argparse.ArgumentParser, command: Command) -> None:
    """``--out``, ``--json``, ``--meshcat``, ``--no-hold``, ``--config``, ``--set``: every command."""
    shared = parser.add_argument_group("shared by every command")
    shared.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        help="folder for figures, tables, replays and the gain cache (default: out/)",
    )
    shared.add_argument("--json", action="store_true", help="print the results as JSON on stdout")
    shared.add_argument(
        "--meshcat",
        action="store_true",
        help=command.meshcat or "(this command has no 3-D view: an error here)",
    )
    shared.add_argument(
        "--no-hold",
        action="store_true",
        help="with --meshcat: exit at the end instead of serving until Ctrl-C",
    )
    shared.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="FILE.yaml",
        help=f"{command.schema.__name__} fields as YAML (unknown keys are errors)",
    )
    shared.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="'YAML'",
        help="YAML text laid over --config, e.g. --set 'duration: 2'; repeatable",
    )
    parser.set_defaults(_command=command)


def _flag_values(args) -> dict[str, tuple[str, object]]:
    specs = getattr(args, "_flag_specs", None) or {}
    values = {}
    for key, value in vars(args).items():
        if key.startswith(_FLAG_PREFIX) and value is not None:
            path = key[len(_FLAG_PREFIX) :]
            flag, to_params = specs.get(path, (path, None))
            typed = " ".join(map(str, value)) if isinstance(value, list) else value
            values[path] = (f"{flag} {typed}", value if to_params is None else to_params(value))
    return values


def prepare(args, argv_name: str) -> None:
    """Everything that can be checked before any work: the params of every layer and the output
    folder. Sets ``args.params``; raises ValueError in one line."""
    command: Command = args._command
    if args.meshcat and command.meshcat is None:
        raise ValueError(f"--meshcat: `rdex {argv_name}` has no 3-D view")
    args.params = load_params(
        command.schema, config=args.config, sets=args.sets, flags=_flag_values(args)
    )
    check_out_dir(Path(args.out), "--out")
    if command.uses_gains:
        check_gain_dir(Path(args.out))


def check_out_dir(path: Path, flag: str = "--out") -> None:
    """``path`` is (or can become) a folder this process can write into; else one line why."""
    for parent in (path, *path.parents):
        if parent.exists():
            if not parent.is_dir():
                what = "is a file" if parent == path else f"has {parent} as a file in its way"
                raise ValueError(f"{flag} {path}: {what}; give a folder")
            break
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"{flag} {path}: cannot be created ({err.strerror})") from None
    writable = os.access(path, os.W_OK | os.X_OK)
    if writable:
        try:  # os.access answers for root as if nothing were read-only: try it
            fd, probe = tempfile.mkstemp(dir=path, prefix=".rdex-probe-")
            os.close(fd)
            os.unlink(probe)
        except OSError:
            writable = False
    if not writable:
        raise ValueError(f"{flag} {path}: folder is not writable; give a writable folder")


def check_gain_dir(root: Path) -> None:
    """``root/gains`` is a folder and holds no folder where a gain file belongs."""
    gains = root / "gains"
    if gains.exists() and not gains.is_dir():
        raise ValueError(
            f"--out {root}: {gains} is a file; the gain cache needs a folder there (remove it)"
        )
    if gains.is_dir():
        for entry in gains.glob("*.json"):
            if not entry.is_file():
                raise ValueError(
                    f"--out {root}: {entry} is not a regular file; the gain cache writes there"
                )
        check_out_dir(gains, "--out")


def study_folder(root: Path, folder: str | None) -> Path:
    """``root/folder``, or ``root/folder/standalone`` when ``root/report.html`` (written by
    ``rdex demo``) links files of that folder: a standalone run then never replaces a figure the
    report shows next to its own numbers."""
    if folder is None:
        return root
    out = root / folder
    report = root / "report.html"
    if report.is_file() and out.is_dir():
        text = report.read_text(errors="replace")
        if f"'{folder}/" in text:
            standalone = out / "standalone"
            print(
                f"{report} links {out}/: this run writes to {standalone}/ so the report's figures "
                "stay its own",
                file=sys.stderr,
            )
            out = standalone
    check_out_dir(out)
    return out


def run_study_command(
    args,
    study: Callable[[object, StudyContext], dict],
    *,
    folder: str | None,
    json_name: str | Callable[[object, dict], str] | None = None,
    file_key: str | None = None,
    text: Callable[[dict], str] | None = None,
    replay: str | Callable[[object, dict], str] | None = None,
) -> int:
    """The tail every command shares: out folder, Meshcat, ``study(params, ctx)``, the JSON file
    (atomic; its path added to the printed payload as ``file_key``), JSON or ``text(result)`` on
    stdout, the Meshcat replay (``replay``: its file name), hold."""
    root = Path(args.out)
    out = study_folder(root, folder)
    meshcat = start_meshcat() if args.meshcat else None
    ctx = StudyContext(out=out, root=root, meshcat=meshcat, args=args)
    result = study(args.params, ctx)
    if meshcat is not None and replay is not None:
        name = replay(args.params, result) if callable(replay) else replay
        result["replay"] = save_replay(meshcat, out / name)
    if json_name is not None:
        name = json_name(args.params, result) if callable(json_name) else json_name
        path = write_json(out / name, result)
        if file_key is not None:
            result[file_key] = path
    if args.json:
        print_json(result)
    elif text is not None:
        print(text(result))
    if meshcat is not None:
        keep_meshcat_alive(meshcat, hold=not args.no_hold)
    return 0
