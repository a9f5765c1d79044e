"""Headless Chromium for looking at what we generate as a person would: replays and the report.

Used by the browser tests. Chromium is Debian's ``chromium``
package; ``.ci/run`` installs it when missing.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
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
