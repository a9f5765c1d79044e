"""``rdex play hand | arm``: the simulations live in Meshcat, driven by sliders (docs/play.md).

Both always serve Meshcat (``--meshcat`` is accepted and changes nothing), print the URL and run
until Ctrl-C: the session then stops at once, writes its replay (``--record``) and summary, prints
one line and exits 130, like every other command. A run bounded by ``--duration`` (tests,
scripts) exits 0 at its end.
"""

from __future__ import annotations

import sys

from robust_dexterity.sims.command import Command, add_flag, study_folder
from robust_dexterity.sims.common import print_json, save_replay, start_meshcat
from robust_dexterity.sims.play.arm import ROBOTS, PlayArmParams, run_play_arm
from robust_dexterity.sims.play.hand import CONTROLLER_CHOICES, PlayHandParams, run_play_hand
from robust_dexterity.synthesis.viability import METHODS

MESHCAT_HELP = "accepted for symmetry with the other commands: play always serves Meshcat"


def _serve(args, play, name: str) -> int:
    params = args.params
    meshcat = start_meshcat()
    announced = []

    def announce(t, result) -> None:
        # Once the loop runs: the page then has the scene and the sliders.
        if not announced:
            print(f"open {meshcat.web_url()} and move the sliders; Ctrl-C stops", file=sys.stderr)
            announced.append(t)

    result = play(params, meshcat, on_poll=announce)
    payload = {
        "events": result.events,
        "simulated_time_s": result.simulated_time,
        "wall_time_s": result.wall_time,
        "real_time_factor": result.realtime_factor,
    }
    if params.record:
        payload["replay"] = save_replay(meshcat, study_folder(args.out, "play") / f"{name}.html")
    if args.json:
        print_json(payload)
    else:
        for entry in result.events:
            print(entry)
        print(
            f"simulated {result.simulated_time:.2f} s in {result.wall_time:.2f} s "
            f"(real-time factor {result.realtime_factor:.2f})"
        )
    if any(e.get("kind") == "stopped" and e.get("reason") == "Ctrl-C" for e in result.events):
        print(f"rdex play: {name} stopped by Ctrl-C", file=sys.stderr)
        return 130
    return 0  # a bounded run (--duration) ended by itself


def _register_session(parser) -> None:
    add_flag(
        parser,
        "--duration",
        "duration",
        type=float,
        help="simulated seconds, then exit (default: until Ctrl-C)",
    )
    add_flag(
        parser,
        "--realtime-rate",
        "realtime_rate",
        type=float,
        help="target real-time rate (1; 0: unpaced)",
    )
    add_flag(
        parser,
        "--record",
        "record",
        action="store_const",
        const=True,
        help="save a replay HTML under --out/play (the first --record-seconds of the session)",
    )
    add_flag(
        parser,
        "--record-seconds",
        "record_seconds",
        type=float,
        help="simulated seconds recorded from the start (12: a replay stays under 10 MB)",
    )


def _register_hand(parser) -> None:
    add_flag(parser, "--ic", "ic", type=int, help="initial condition 1 or 2 (Sec. IV-D; 1)")
    add_flag(parser, "--delta", "delta_mm", type=float, help="initial true contact offset, mm (0)")
    add_flag(parser, "--controller", "controller", choices=CONTROLLER_CHOICES, help="gain at start")
    add_flag(parser, "--alpha", "region.alpha", type=float, help="initial D-region alpha, 1/s")
    add_flag(parser, "--r", "region.r", type=float, help="initial D-region radius, 1/s")
    add_flag(parser, "--theta", "region.theta_deg", type=float, help="initial sector, deg")
    _register_session(parser)


def _register_arm(parser) -> None:
    add_flag(parser, "--robot", "robot", choices=tuple(ROBOTS), help="robot (baxter)")
    add_flag(parser, "--method", "method", choices=METHODS, help="filter at start (robust)")
    add_flag(parser, "--level", "level", type=float, help="w_max / a_max at start (1/3)")
    _register_session(parser)


COMMANDS = {
    "hand": Command(
        help="the hand-object contact simulation with sliders",
        schema=PlayHandParams,
        register=_register_hand,
        run=lambda args: _serve(args, run_play_hand, "play_hand"),
        meshcat=MESHCAT_HELP,
        uses_gains=True,
    ),
    "arm": Command(
        help="a robot under the robust viability filter with sliders",
        schema=PlayArmParams,
        register=_register_arm,
        run=lambda args: _serve(args, run_play_arm, "play_arm"),
        meshcat=MESHCAT_HELP,
    ),
}
