"""``rdex``: the command line of robust-dexterity.

Each command group lives in its study package's ``cli.py`` and exposes ``COMMANDS`` (name ->
:class:`~robust_dexterity.sims.command.Command`) or, for a group that is one command, ``COMMAND``.
This file lists the groups, adds the shared flags to every command once, loads each command's
params (defaults -> ``--config`` -> ``--set`` -> flags) before any work, and turns bad input,
solver failures and Ctrl-C into one line.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import signal
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from robust_dexterity.sims.command import Command

# robust_dexterity.sims.command (and so pydrake) is imported inside main(), where a Ctrl-C during
# its start-up is the one line "rdex: interrupted" instead of a traceback.

# (module, one-line help). Modules are imported only when their command runs, so `rdex --help`
# stays fast and one broken group cannot hide the others.
COMMAND_GROUPS: dict[str, tuple[str, str]] = {
    "viability": (
        "robust_dexterity.sims.viability.cli",
        "robust viability filter: single joint and Baxter arm",
    ),
    "demo": (
        "robust_dexterity.sims.demo.cli",
        "run every study and write its figures and tables under --out",
    ),
    "hand": (
        "robust_dexterity.sims.hand.cli",
        "planar two-finger hand: model info, Meshcat view, closed-loop sims",
    ),
    "arm-hand": (
        "robust_dexterity.sims.arm_hand.cli",
        "Baxter carrying the two-finger hand: both guarantees at once",
    ),
    "kernel": (
        "robust_dexterity.sims.kernels.cli",
        "viability kernels under torque limits: pendulum and double pendulum",
    ),
    "play": ("robust_dexterity.sims.play.cli", "live Meshcat with sliders: the hand and the arm"),
    "synth": (
        "robust_dexterity.sims.hand.synth_cli",
        "scenario LMI synthesis of the object-level controllers",
    ),
}

# Exit status of a run stopped by Ctrl-C (128 + SIGINT), as a shell reports it.
INTERRUPTED = 128 + signal.SIGINT


class _Parser(argparse.ArgumentParser):
    """argparse with its errors in one line (the usage is one ``--help`` away)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def version() -> str:
    try:
        return importlib.metadata.version("robust-dexterity")
    except importlib.metadata.PackageNotFoundError:  # a source tree without installation
        return "unknown (not installed)"


def _add_command(subparsers, name: str, command: Command) -> None:
    parser = subparsers.add_parser(
        name, help=command.help, description=command.description or command.help
    )
    command.register(parser)
    from robust_dexterity.sims.command import add_shared_flags

    add_shared_flags(parser, command)


def _register_group(subparsers, name: str, module_name: str, help_text: str) -> None:
    module = importlib.import_module(module_name)
    if hasattr(module, "COMMAND"):
        _add_command(subparsers, name, module.COMMAND)
        return
    parser = subparsers.add_parser(
        name, help=help_text, description=module.__doc__.split("\n\n")[0]
    )
    commands = parser.add_subparsers(dest="subcommand", metavar="SUBCOMMAND", required=True)
    for sub, command in module.COMMANDS.items():
        _add_command(commands, sub, command)


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    parser = _Parser(
        prog="rdex",
        description="robust-dexterity: scenario LMI in-hand manipulation and robust viability.",
    )
    parser.add_argument("--version", action="version", version=f"rdex {version()}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    argv = sys.argv[1:] if argv is None else argv
    chosen = next((a for a in argv if not a.startswith("-")), None)
    for name, (module_name, help_text) in COMMAND_GROUPS.items():
        if name == chosen:
            _register_group(subparsers, name, module_name, help_text)
        else:
            subparsers.add_parser(name, help=help_text, add_help=False)
    return parser


def _name(args) -> str:
    sub = getattr(args, "subcommand", None)
    return f"{args.command} {sub}" if sub else args.command


def _caused_by_interrupt(err: BaseException) -> bool:
    while err is not None:
        if isinstance(err, KeyboardInterrupt):
            return True
        err = err.__cause__ or err.__context__
    return False


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        parser = build_parser(argv)
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        print("rdex: interrupted", file=sys.stderr)
        return INTERRUPTED
    except ImportError as err:
        # Ctrl-C while a compiled module (pydrake) initializes surfaces as its ImportError.
        if not _caused_by_interrupt(err):
            raise
        print("rdex: interrupted", file=sys.stderr)
        return INTERRUPTED
    name = _name(args)
    try:
        from robust_dexterity.sims.command import prepare

        prepare(args, name)  # every layer of params and the output folder, before any work
        return int(args._command.run(args) or 0)
    except (ValueError, RuntimeError) as err:
        # Bad input and solver failures end with their message, not a traceback.
        message = " ".join(str(err).split())
        print(f"rdex {name}: error: {message}", file=sys.stderr)
        return 2
    except OSError as err:
        # A file system or network fault met during the work (a disk full, a folder removed, an
        # unreachable scheduler): one line naming it, not a traceback.
        where = f" ({err.filename})" if getattr(err, "filename", None) else ""
        print(f"rdex {name}: error: {err.strerror or err}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # Files are written atomically (temporary file, then replace): each is as it was or
        # complete. One line, no traceback.
        print(f"rdex {name}: interrupted", file=sys.stderr)
        return INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
