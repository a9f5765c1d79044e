"""A real browser (headless Chromium) looks at what the demo generates: the Meshcat replay of the
hand (``rdex hand show``'s, written by the demo's hand stage) and the demo's report with its figures.

The arm-hand replay (Baxter's COLLADA meshes, ~40 MB) takes headless Chromium's software renderer
minutes, so the default test uses the hand's; ``test_arm_hand_replay_draws_the_scene`` (slow) checks
the arm-hand replay too.

Chromium is Debian's ``chromium`` package; ``.ci/run`` installs it when missing. Without it these
tests are skipped with a message saying so (and fail under CI, where it must be present): they never
pass without a browser.
"""

import os
import re

import pytest
from robust_dexterity.sims.demo import study as demo

from tests import browser

pytestmark = pytest.mark.skipif(
    browser.find_chromium() is None and not os.environ.get("CI"),
    reason="headless Chromium is not installed: `apt-get install chromium` (.ci/run does this); "
    "the replay and report browser checks did NOT run",
)


def _empty_replay(path):
    """A Meshcat replay of an empty scene: the background a drawn scene is compared against."""
    from pydrake.geometry import Meshcat, MeshcatVisualizer
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.001)
    plant.Finalize()
    meshcat = Meshcat()
    visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    simulator = Simulator(builder.Build())
    visualizer.StartRecording()
    simulator.AdvanceTo(0.01)
    visualizer.PublishRecording()
    path.write_text(meshcat.StaticHtml())
    return path


@pytest.fixture(scope="module")
def demo_output(tmp_path_factory):
    """The demo's hand-model and single-joint stages (quick), with a Meshcat to record replays."""
    from pydrake.geometry import Meshcat

    out = tmp_path_factory.mktemp("demo_browser")
    config = demo.DemoConfig(stages=["hand_model", "viability_joint"])
    result = demo.run_demo(out, config, quick=True, meshcat=Meshcat(), progress=False)
    assert result.exit_status == 0, [o.message for o in result.outcomes]
    return out


def _check_replay_draws(replay, tmp_path, minimum: float, **screenshot_args) -> None:
    assert replay.is_file()
    # Self-contained: no script, stylesheet or mesh is fetched from the network.
    remote = re.findall(
        r"<(?:script|link|img)\b[^>]*\b(?:src|href)=[\"']?(?:https?:)?//", replay.read_text()
    )
    assert not remote, f"{replay.name} loads resources from the network: {remote[:3]}"
    scene = browser.screenshot(replay, tmp_path / "scene.png", **screenshot_args)
    empty = browser.screenshot(_empty_replay(tmp_path / "empty.html"), tmp_path / "empty.png")
    drawn = browser.changed_pixel_fraction(scene, empty)
    assert drawn > minimum, f"only {drawn:.4%} of the pixels of {replay.name} differ from empty"


def test_hand_replay_draws_the_scene(demo_output, tmp_path):
    # Fingers and object: a few thousand pixels of the default 1000x700 view.
    _check_replay_draws(demo_output / "hand" / "hand_show.html", tmp_path, 0.002)


@pytest.mark.slow
def test_arm_hand_replay_draws_the_scene(tmp_path):
    from pydrake.geometry import Meshcat
    from robust_dexterity.sims.arm_hand.study import ArmHandParams, run_arm_hand

    result = run_arm_hand(
        ArmHandParams(duration=0.2), tmp_path / "run", Meshcat(), baseline=False, progress=False
    )
    # Baxter fills a large part of the view; its COLLADA meshes render slowly in software.
    _check_replay_draws(result.replay, tmp_path, 0.01, budget_ms=60000, timeout_s=900)


def test_demo_report_images_load(demo_output, tmp_path):
    report = demo_output / "report.html"
    loaded, total = browser.report_images_loaded(report)
    assert total >= 5, f"the report has only {total} images"
    assert loaded == total, f"{total - loaded} of {total} report images did not load"
    shot = browser.screenshot(report, tmp_path / "report.png")
    pixels = browser.load_rgb(shot)
    # Not a blank page: text, tables and figures darken a visible share of the first screen.
    assert (pixels.min(axis=-1) < 200).mean() > 0.01
