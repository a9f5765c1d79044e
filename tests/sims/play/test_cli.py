"""rdex play: a bounded run records a replay of bounded size; bad input is a one-line error."""

import json
import os

import pytest
from robust_dexterity.sims.cli import main

from tests import browser


def test_a_session_longer_than_the_recording_window_stays_under_10_mb(tmp_path, capsys):
    """Recording stops at the window (12 s by default), so the replay of Baxter's meshes plus
    the whole window stays under 10 MB however long the session runs."""
    args = ["play", "arm", "--duration", "12.5", "--realtime-rate", "0", "--record", "--json"]
    assert main([*args, "--out", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    events = json.loads(captured.out)["events"]
    assert next(e for e in events if e["kind"] == "recording stopped")["t"] >= 12.0
    size_mb = (tmp_path / "play" / "play_arm.html").stat().st_size / 1e6
    assert size_mb <= 10.0, f"the 12 s window is {size_mb:.1f} MB"
    assert f"({size_mb:.1f} MB)" in captured.err  # save_replay prints the size


def test_play_arm_records_a_small_replay(tmp_path, capsys):
    args = ["play", "arm", "--duration", "0.5", "--realtime-rate", "0", "--record"]
    assert main([*args, "--out", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    replay = tmp_path / "play" / "play_arm.html"
    size_mb = replay.stat().st_size / 1e6
    assert size_mb <= 10.0, f"{replay} is {size_mb:.1f} MB"
    assert f"({size_mb:.1f} MB)" in captured.err  # save_replay prints the size
    if browser.find_chromium() is not None or os.environ.get("CI"):
        empty = tmp_path / "empty.html"
        empty.write_text("<html><body style='margin:0;background:#fff'></body></html>")
        shot = browser.screenshot(replay, tmp_path / "replay.png", wall_ms=20000)
        blank = browser.screenshot(empty, tmp_path / "blank.png")
        assert browser.changed_pixel_fraction(shot, blank) > 0.05


@pytest.mark.parametrize(
    "args, message",
    [
        (["play", "hand", "--delta", "9"], "delta"),
        (["play", "hand", "--controller", "opt"], "invalid choice"),
        (["play", "arm", "--level", "2"], "level"),
    ],
)
def test_bad_input_is_an_error(args, message, capsys):
    try:
        code = main([*args, "--duration", "0.1"])
    except SystemExit as exit_:  # argparse choices
        code = exit_.code
    assert code == 2
    assert message in capsys.readouterr().err
