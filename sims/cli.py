"""``rdex``: the command line of robust-dexterity.

Each command group lives in its own ``sims`` module exposing ``register(subparsers)``; this file
only lists them, so ``rdex --help`` shows every command in one place.
"""

from __future__ import annotations

import argparse
import importlib
import sys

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


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rdex",
        description="robust-dexterity: scenario LMI in-hand manipulation and robust viability.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    argv = sys.argv[1:] if argv is None else argv
    chosen = argv[0] if argv else None
    for name, (module_name, help_text) in COMMAND_GROUPS.items():
        if name == chosen:
            importlib.import_module(module_name).register(subparsers, name, help_text)
        else:
            subparsers.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except (ValueError, RuntimeError) as err:
        # Bad input and solver failures end with their message, not a traceback.
        print(f"rdex {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
