"""rdex play: a bounded run records a replay of bounded size; an open session serves until Ctrl-C;
bad input is a one-line error."""

import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.request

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
    assert "open http://" in captured.err  # the live page's URL
    if browser.find_chromium() is not None or os.environ.get("CI"):
        empty = tmp_path / "empty.html"
        empty.write_text("<html><body style='margin:0;background:#fff'></body></html>")
        shot = browser.screenshot(replay, tmp_path / "replay.png", wall_ms=20000)
        blank = browser.screenshot(empty, tmp_path / "blank.png")
        assert browser.changed_pixel_fraction(shot, blank) > 0.05


class _Lines:
    """The lines a child writes to a pipe, read by a thread (select on a buffered text stream
    would miss lines already read into its buffer)."""

    def __init__(self, stream):
        self._queue = queue.Queue()
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream):
        for line in stream:
            self._queue.put(line)
        self._queue.put(None)

    def wait_for(self, text: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self._queue.get(timeout=left)
            except queue.Empty:
                break
            if line is None:
                raise AssertionError(f"the command ended before printing {text!r}")
            if text in line:
                return line
        raise AssertionError(f"no line with {text!r} within {timeout_s} s")


def test_a_session_serves_until_ctrl_c(tmp_path):
    """`rdex play arm` without --duration: prints the URL, serves the live page until Ctrl-C, then
    stops at once with one line and exit status 130 (issue 13's contract for every command)."""
    code = "from robust_dexterity.sims.cli import main; raise SystemExit(main())"
    argv = [sys.executable, "-c", code, "play", "arm", "--out", str(tmp_path)]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        lines = _Lines(proc.stderr)
        url = re.search(r"open (\S+)", lines.wait_for("open http://", 120)).group(1)
        with urllib.request.urlopen(url, timeout=30) as page:
            assert "meshcat" in page.read().decode().lower()
        time.sleep(1.0)  # the session runs
        assert proc.poll() is None
        proc.send_signal(signal.SIGINT)
        lines.wait_for("stopped by Ctrl-C", 60)
        assert proc.wait(timeout=60) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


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
