"""Headless Chromium for looking at what we generate as a person would: replays and the report.

Used by the browser tests. Chromium is Debian's ``chromium``
package; ``.ci/run`` installs it when missing.
"""

from __future__ import annotations

import base64
import json
import os
import re
import select
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from robust_dexterity.sims.report import IMAGE_CHECK_ID

# Flags that keep headless Chromium from reaching out to the network on start (the machine has none).
_QUIET_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)


def find_chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _require_chromium() -> str:
    path = find_chromium()
    if path is None:
        raise RuntimeError(
            "headless Chromium was not found on PATH; install Debian's 'chromium' package "
            "(`apt-get install chromium`; .ci/run does this when it is missing)"
        )
    return path


def _run(args: list[str], timeout_s: float) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory(prefix="rdex-chromium-") as profile:
        return subprocess.run(
            [_require_chromium(), *_QUIET_FLAGS, f"--user-data-dir={profile}", *args],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=False,
        )


def screenshot(
    html: Path,
    png: Path,
    *,
    size=(1000, 700),
    budget_ms: int = 8000,
    timeout_s: float = 120,
    wall_ms: int | None = None,
) -> Path:
    """Renders ``html`` (a local file) and writes a PNG screenshot: after ``budget_ms`` of virtual
    time, or after ``wall_ms`` of wall-clock time when given (a replay streaming megabytes of
    meshes can keep Chromium's virtual clock from ever reaching its budget)."""
    html = Path(html).resolve()
    if not html.is_file():
        raise FileNotFoundError(f"no HTML file at {html}")
    png = Path(png).resolve()
    png.parent.mkdir(parents=True, exist_ok=True)
    result = _run(
        [
            f"--window-size={size[0]},{size[1]}",
            f"--timeout={wall_ms}" if wall_ms is not None else f"--virtual-time-budget={budget_ms}",
            f"--screenshot={png}",
            html.as_uri(),
        ],
        timeout_s,
    )
    if not png.is_file():
        raise RuntimeError(f"chromium wrote no screenshot of {html}: {result.stderr[-2000:]}")
    return png


def dump_dom(html: Path, *, budget_ms: int = 5000, timeout_s: float = 120) -> str:
    """The DOM of ``html`` after its scripts ran (as Chromium's --dump-dom prints it)."""
    html = Path(html).resolve()
    result = _run([f"--virtual-time-budget={budget_ms}", "--dump-dom", html.as_uri()], timeout_s)
    if result.returncode != 0 or "<html" not in result.stdout.lower():
        raise RuntimeError(f"chromium could not load {html}: {result.stderr[-2000:]}")
    return result.stdout


def load_rgb(png: Path) -> np.ndarray:
    """(H, W, 3) uint8 pixels of a PNG."""
    import matplotlib.image

    pixels = matplotlib.image.imread(str(png))
    if pixels.dtype != np.uint8:
        pixels = np.round(pixels * 255).astype(np.uint8)
    return pixels[..., :3]


def changed_pixel_fraction(png: Path, baseline_png: Path, *, threshold: int = 30) -> float:
    """Fraction of pixels whose colour differs from the baseline by more than ``threshold`` in any
    channel: with an empty scene as baseline, how much of the picture the scene itself draws."""
    scene, empty = load_rgb(png), load_rgb(baseline_png)
    if scene.shape != empty.shape:
        raise ValueError(f"screenshots differ in size: {scene.shape} vs {empty.shape}")
    diff = np.abs(scene.astype(int) - empty.astype(int)).max(axis=-1)
    return float(np.mean(diff > threshold))


_IMAGE_CHECK_RE = re.compile(
    rf'id="{IMAGE_CHECK_ID}"[^>]*data-loaded="(\d+)"[^>]*data-total="(\d+)"'
)


def report_images_loaded(html: Path) -> tuple[int, int]:
    """(loaded, total) images of a report written by :mod:`sims.report`, as the browser saw them."""
    dom = dump_dom(html)
    match = _IMAGE_CHECK_RE.search(dom)
    if match is None:
        raise RuntimeError(f"{html} has no image check element (not a report from sims.report?)")
    return int(match.group(1)), int(match.group(2))


class LivePage:
    """A live page in headless Chromium, driven over the DevTools protocol on a pipe.

    ``--dump-dom`` and ``--screenshot`` wait for the page to settle (virtual time or a wall-clock
    timeout), which a live Meshcat page streaming meshes may never do. Here Chromium is started
    with ``--remote-debugging-pipe`` (commands on fd 3, answers on fd 4, NUL-separated JSON), so
    a test reads the DOM and takes screenshots *while* the page streams, as often as it likes.
    Standard library only; use as a context manager (closing ends Chromium).
    """

    def __init__(self, url: str, *, size=(1000, 700)):
        self._profile = tempfile.TemporaryDirectory(prefix="rdex-chromium-")
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()

        def pipes_on_3_and_4():  # runs in the child, before exec
            os.dup2(to_child_r, 3)
            os.dup2(from_child_w, 4)

        self._proc = subprocess.Popen(
            [
                _require_chromium(),
                *_QUIET_FLAGS,
                f"--user-data-dir={self._profile.name}",
                f"--window-size={size[0]},{size[1]}",
                "--remote-debugging-pipe",
                url,
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            pass_fds=(3, 4),
            preexec_fn=pipes_on_3_and_4,
        )
        os.close(to_child_r)
        os.close(from_child_w)
        self._buffer, self._next_id, self._session = b"", 0, None
        self._size = size

    def __enter__(self) -> LivePage:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._proc.poll() is None:
            try:
                self._send("Browser.close", timeout_s=5)
            except (RuntimeError, OSError):
                pass
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        for fd in (self._to_child, self._from_child):
            try:
                os.close(fd)
            except OSError:
                pass
        self._profile.cleanup()

    def _read_message(self, deadline: float) -> dict:
        while b"\0" not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._from_child], [], [], left)[0]:
                raise RuntimeError("chromium did not answer over the DevTools pipe in time")
            chunk = os.read(self._from_child, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed the DevTools pipe")
            self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)

    def _send(self, method: str, params=None, *, session: bool = False, timeout_s=30.0) -> dict:
        self._next_id += 1
        command = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            command["sessionId"] = self._page_session(timeout_s)
        os.write(self._to_child, json.dumps(command).encode() + b"\0")
        deadline = time.monotonic() + timeout_s
        while True:  # events (no "id") are skipped: no domain is enabled
            message = self._read_message(deadline)
            if message.get("id") == command["id"]:
                if "error" in message:
                    raise RuntimeError(f"DevTools {method}: {message['error']}")
                return message.get("result", {})

    def _page_session(self, timeout_s: float) -> str:
        if self._session is None:
            deadline = time.monotonic() + timeout_s
            while True:
                targets = self._send("Target.getTargets", timeout_s=timeout_s)["targetInfos"]
                pages = [t for t in targets if t["type"] == "page"]
                if pages:
                    break
                if time.monotonic() > deadline:
                    raise RuntimeError("chromium opened no page")
                time.sleep(0.1)
            attached = self._send(
                "Target.attachToTarget",
                {"targetId": pages[0]["targetId"], "flatten": True},
                timeout_s=timeout_s,
            )
            self._session = attached["sessionId"]
            # The viewport the one-shot screenshots have (a window of that size has a smaller one).
            width, height = self._size
            self._send(
                "Emulation.setDeviceMetricsOverride",
                {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False},
                session=True,
                timeout_s=timeout_s,
            )
        return self._session

    # Generous: on a loaded machine Chromium's start and a page busy parsing meshes take long.
    def evaluate(self, expression: str, *, timeout_s: float = 120.0):
        """The value of a JavaScript expression in the page (JSON-serializable results)."""
        result = self._send(
            "Runtime.evaluate",
            {"expression": expression, "returnByValue": True},
            session=True,
            timeout_s=timeout_s,
        )
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression!r} raised in the page: {result['exceptionDetails']}")
        return result["result"].get("value")

    def wait_for(self, expression: str, *, timeout_s: float = 120.0, poll_s: float = 0.2):
        """Polls ``expression`` until it is truthy; returns its value (RuntimeError on timeout)."""
        deadline = time.monotonic() + timeout_s
        while True:
            value = self.evaluate(expression, timeout_s=timeout_s)
            if value:
                return value
            if time.monotonic() > deadline:
                raise RuntimeError(f"{expression!r} still false after {timeout_s} s")
            time.sleep(poll_s)

    def screenshot(self, png: Path, *, timeout_s: float = 120.0) -> Path:
        """A PNG of what the page shows now."""
        data = self._send(
            "Page.captureScreenshot", {"format": "png"}, session=True, timeout_s=timeout_s
        )["data"]
        png = Path(png)
        png.parent.mkdir(parents=True, exist_ok=True)
        png.write_bytes(base64.b64decode(data))
        return png


# ---- what a self-contained Meshcat replay holds ------------------------------------------------

_EMBEDDED_COMMAND_RE = re.compile(
    r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)'
)


def _unpack(data: bytes, at: int = 0):
    """(value, next offset) of the MessagePack object at ``data[at]`` (the subset Meshcat writes:
    nil, bool, ints, floats, str, bin, ext, arrays, maps)."""
    import struct

    tag = data[at]
    at += 1
    if tag <= 0x7F:
        return tag, at
    if tag >= 0xE0:
        return tag - 0x100, at
    if 0x80 <= tag <= 0x8F or tag in (0xDE, 0xDF):
        if tag <= 0x8F:
            n = tag & 0x0F
        else:
            size = 2 if tag == 0xDE else 4
            n, at = int.from_bytes(data[at : at + size], "big"), at + size
        out = {}
        for _ in range(n):
            key, at = _unpack(data, at)
            out[key], at = _unpack(data, at)
        return out, at
    if 0x90 <= tag <= 0x9F or tag in (0xDC, 0xDD):
        if tag <= 0x9F:
            n = tag & 0x0F
        else:
            size = 2 if tag == 0xDC else 4
            n, at = int.from_bytes(data[at : at + size], "big"), at + size
        out = []
        for _ in range(n):
            item, at = _unpack(data, at)
            out.append(item)
        return out, at
    if 0xA0 <= tag <= 0xBF or tag in (0xD9, 0xDA, 0xDB):
        if tag <= 0xBF:
            n = tag & 0x1F
        else:
            size = {0xD9: 1, 0xDA: 2, 0xDB: 4}[tag]
            n, at = int.from_bytes(data[at : at + size], "big"), at + size
        return data[at : at + n].decode(), at + n
    if tag == 0xC0:
        return None, at
    if tag in (0xC2, 0xC3):
        return tag == 0xC3, at
    if tag in (0xC4, 0xC5, 0xC6):
        size = {0xC4: 1, 0xC5: 2, 0xC6: 4}[tag]
        n, at = int.from_bytes(data[at : at + size], "big"), at + size
        return data[at : at + n], at + n
    if tag in (0xC7, 0xC8, 0xC9):  # ext: typed arrays (vertex buffers); kept as raw bytes
        size = {0xC7: 1, 0xC8: 2, 0xC9: 4}[tag]
        n, at = int.from_bytes(data[at : at + size], "big"), at + size
        return data[at + 1 : at + 1 + n], at + 1 + n
    if 0xD4 <= tag <= 0xD8:  # fixext 1..16
        n = 1 << (tag - 0xD4)
        return data[at + 1 : at + 1 + n], at + 1 + n
    if tag == 0xCA:
        return struct.unpack(">f", data[at : at + 4])[0], at + 4
    if tag == 0xCB:
        return struct.unpack(">d", data[at : at + 8])[0], at + 8
    if 0xCC <= tag <= 0xCF:
        size = 1 << (tag - 0xCC)
        return int.from_bytes(data[at : at + size], "big"), at + size
    if 0xD0 <= tag <= 0xD3:
        size = 1 << (tag - 0xD0)
        return int.from_bytes(data[at : at + size], "big", signed=True), at + size
    raise ValueError(f"not a MessagePack type byte: {tag:#x} at offset {at - 1}")


def replay_commands(html: Path) -> list[dict]:
    """The Meshcat commands a self-contained replay (``Meshcat.StaticHtml()``) replays on load."""
    text = Path(html).read_text()
    return [_unpack(base64.b64decode(blob))[0] for blob in _EMBEDDED_COMMAND_RE.findall(text)]


def animation_tracks(html: Path) -> dict[tuple[str, str], list]:
    """{(path, track name): keyframes [{"time": frame, "value": ...}]} of a replay's animation."""
    tracks = {}
    for command in replay_commands(html):
        if command.get("type") != "set_animation":
            continue
        for animation in command["animations"]:
            for track in animation["clip"]["tracks"]:
                tracks[(animation["path"], track["name"])] = track["keys"]
    return tracks
