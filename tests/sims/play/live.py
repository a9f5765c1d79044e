"""Headless Chromium on a LIVE Meshcat page while a play loop runs in this process.

Meshcat may only be called from the thread that created it, so the play loop stays on the test's
thread. The page is looked at through :class:`tests.browser.LivePage`: Chromium driven over the
DevTools pipe, polled from the loop's ``on_poll`` without blocking it; it reads the control panel
and the three.js scene while the page streams and takes a screenshot when the scene is complete.
:class:`PageCheck` wraps the steps the browser tests share. (One-shot ``--dump-dom`` runs in a
helper thread were dropped: on two loaded cores their virtual-time budget could take minutes.)
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from pydrake.geometry import Role, SceneGraph
from pydrake.multibody.plant import MultibodyPlant

from tests import browser

# JavaScript run in the Meshcat page (Drake's meshcat.html keeps the viewer in a global `viewer`).
CONTROL_NAMES_JS = "Array.from(document.querySelectorAll('.property-name'), e => e.textContent)"
# Counts animation frames from now on (the viewer renders in its own requestAnimationFrame loop).
COUNT_FRAMES_JS = (
    "window.rdexFrames = 0;"
    " (function count() { window.rdexFrames++; requestAnimationFrame(count); })(); true"
)
MESH_COUNT_JS = (
    "(() => { if (typeof viewer === 'undefined') return 0; let n = 0;"
    " viewer.scene.traverse(o => { if (o.isMesh) n++; }); return n; })()"
)


def slider_value_js(name: str) -> str:
    """The number a slider of the control panel shows (dat.gui: a text input beside the name)."""
    return (
        "(() => { for (const e of document.querySelectorAll('.property-name'))"
        f" if (e.textContent === {json.dumps(name)}) {{"
        " const input = e.parentElement.querySelector('input');"
        " return input ? Number(input.value) : null; } return null; })()"
    )


def illustration_count(add_model) -> int:
    """Visual geometries a model registers (each is at least one three.js mesh in the page)."""
    scene_graph = SceneGraph()
    plant = MultibodyPlant(time_step=0.0)
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    add_model(plant)
    if not plant.is_finalized():
        plant.Finalize()
    return len(scene_graph.model_inspector().GetAllGeometryIds(Role.kIllustration))


class PageCheck:
    """Opens ``url`` in a :class:`browser.LivePage` and, polled from a play loop, reports when the
    page is complete: every control in ``controls`` is in the panel and the scene holds at least
    ``meshes`` meshes. Then it takes the screenshot ``png``. Each :meth:`poll` costs one or two
    DevTools round trips (milliseconds), so the simulation keeps running while the page loads."""

    def __init__(self, url: str, png: Path, controls, meshes: int, *, timeout_s: float = 180.0):
        self.url, self.png, self.controls, self.meshes = url, Path(png), tuple(controls), meshes
        self.timeout_s = timeout_s
        self.page: browser.LivePage | None = None
        self.names: list[str] = []
        self.mesh_count = 0
        self.ready_after_s: float | None = None
        self._start = 0.0

    def poll(self) -> bool:
        """True once the panel and the scene are complete (and the screenshot taken)."""
        if self.ready_after_s is not None:
            return True
        if self.page is None:
            self.page, self._start = browser.LivePage(self.url), time.perf_counter()
            return False
        self.names = self.page.evaluate(CONTROL_NAMES_JS) or []
        self.mesh_count = self.page.evaluate(MESH_COUNT_JS) or 0
        if all(c in self.names for c in self.controls) and self.mesh_count >= self.meshes:
            self.page.screenshot(self.png)
            self.ready_after_s = time.perf_counter() - self._start
            return True
        if time.perf_counter() - self._start > self.timeout_s:
            missing = [c for c in self.controls if c not in self.names]
            raise RuntimeError(
                f"after {self.timeout_s} s the page has {self.mesh_count} of {self.meshes} meshes "
                f"and lacks the controls {missing}"
            )
        return False

    def slider(self, name: str) -> float | None:
        return self.page.evaluate(slider_value_js(name))

    def close(self) -> None:
        if self.page is not None:
            self.page.close()


def empty_page_screenshot(png: Path) -> Path:
    """A screenshot of a Meshcat page with nothing added (the baseline of 'the scene is drawn'),
    taken once the viewer exists and has rendered a few frames."""
    from pydrake.geometry import Meshcat

    empty = Meshcat()
    with browser.LivePage(empty.web_url()) as page:
        page.wait_for("typeof viewer !== 'undefined'")
        page.evaluate(COUNT_FRAMES_JS)
        page.wait_for("window.rdexFrames > 3")
        return page.screenshot(png)
