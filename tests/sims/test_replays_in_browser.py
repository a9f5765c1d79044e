"""A real browser looks at what we generate: a Meshcat replay and the HTML report.

Chromium is Debian's package; .ci/run installs it. Where it is missing the tests are skipped with a
message saying so (and fail under CI, where it must be there): they never pass without a browser.
"""

import os

import matplotlib.pyplot as plt
import pytest
from robust_dexterity.models import make_parser
from robust_dexterity.sims.report import Comparison, Section, write_report

from tests import browser

pytestmark = pytest.mark.skipif(
    browser.find_chromium() is None and not os.environ.get("CI"),
    reason="headless Chromium not installed: `apt-get install chromium` (.ci/run does this)",
)

BOX_SDF = """<?xml version="1.0"?>
<sdf version="1.7"><model name="box"><link name="box">
  <visual name="v"><geometry><box><size>0.6 0.4 0.3</size></box></geometry>
    <material><diffuse>0.9 0.1 0.1 1</diffuse></material></visual>
</link></model></sdf>"""


def _replay(path, with_box: bool):
    from pydrake.geometry import Meshcat, MeshcatVisualizer
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.001)
    if with_box:
        make_parser(plant).AddModelsFromString(BOX_SDF, "sdf")
    plant.Finalize()
    meshcat = Meshcat()
    visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    visualizer.StartRecording()
    simulator.AdvanceTo(0.05)
    visualizer.PublishRecording()
    path.write_text(meshcat.StaticHtml())
    return path


def test_replay_draws_the_scene(tmp_path):
    scene = browser.screenshot(_replay(tmp_path / "scene.html", True), tmp_path / "scene.png")
    empty = browser.screenshot(_replay(tmp_path / "empty.html", False), tmp_path / "empty.png")
    drawn = browser.changed_pixel_fraction(scene, empty)
    # The box covers several thousand pixels of the 1000x700 view.
    assert drawn > 0.003, f"only {drawn:.4%} of the pixels differ from an empty scene"


def test_report_images_load(tmp_path):
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    figure = tmp_path / "figs" / "line.png"
    figure.parent.mkdir()
    fig.savefig(figure)
    plt.close(fig)
    section = Section(
        "numbers",
        figures=[figure],
        comparisons=[Comparison("N", "110", "111", "the paper rounds up")],
    )
    report = write_report(tmp_path / "report.html", "test report", [section])
    assert browser.report_images_loaded(report) == (1, 1)


def test_report_missing_image_is_seen(tmp_path):
    report = write_report(
        tmp_path / "report.html", "broken", [Section("x", figures=[tmp_path / "absent.png"])]
    )
    assert browser.report_images_loaded(report) == (0, 1)
