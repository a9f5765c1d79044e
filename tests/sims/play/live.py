"""Headless Chromium on a LIVE Meshcat page while a play loop runs in this process.

Meshcat may only be called from the thread that created it, so the play loop stays on the test's
thread and Chromium runs in a helper thread (:class:`BrowserLook`), started from the loop's
``on_poll`` callback. Live pages stream without end, so Chromium is given a virtual-time budget
(it renders what arrived, then stops) rather than waiting for the network to go idle.
"""

from __future__ import annotations

import re
import threading
from pathlib import Path

from tests import browser


class BrowserLook:
    """Screenshot and DOM of ``url``, taken in a background thread."""

    def __init__(self, url: str, png: Path, *, budget_ms: int = 6000, dom: bool = True):
        self.url, self.png, self.budget_ms, self.want_dom = url, Path(png), budget_ms, dom
        self.dom: str | None = None
        self.error: str | None = None
        self._thread = threading.Thread(target=self._look, daemon=True)

    def start(self) -> None:
        if not self._thread.is_alive() and self.dom is None and self.error is None:
            self._thread.start()

    @property
    def started(self) -> bool:
        return self._thread.ident is not None

    @property
    def done(self) -> bool:
        return self.dom is not None or self.error is not None

    def _look(self) -> None:
        try:
            # The screenshot is taken after a wall-clock timeout (the scene arrives within it);
            # the control panel is built by scripts that run in virtual time.
            stop = f"--timeout={self.budget_ms}"
            browser._run(["--window-size=1000,700", stop, f"--screenshot={self.png}", self.url], 60)
            if not self.want_dom:
                self.dom = ""
                return
            budget = f"--virtual-time-budget={self.budget_ms}"
            self.dom = browser._run([budget, "--dump-dom", self.url], 90).stdout
        except Exception as err:  # reported by the test, which fails on it
            self.error = repr(err)


def control_names(dom: str) -> list[str]:
    """The names of the controls in Meshcat's panel (sliders, buttons) as the browser built it."""
    return re.findall(r'class="property-name"[^>]*>([^<]*)', dom)


def empty_page_screenshot(png: Path) -> Path:
    """A screenshot of a Meshcat page with nothing added (the baseline of 'the scene is drawn')."""
    from pydrake.geometry import Meshcat

    empty = Meshcat()
    args = ["--window-size=1000,700", "--timeout=4000", f"--screenshot={png}"]
    browser._run([*args, empty.web_url()], 120)
    return png
