"""``rdex demo``: the orchestration runs every stage, writes the report with its figures, and a
failing stage is reported and fails the exit status (sims/demo/study.py, sims/demo/cli.py)."""

import json
import re
from pathlib import Path

import pytest
from robust_dexterity.sims.cli import main
from robust_dexterity.sims.demo import study as demo


@pytest.fixture(scope="module")
def quick_demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    status = main(["demo", "--quick", "--out", str(out)])
    return out, status


def _images(report: Path) -> list[Path]:
    sources = re.findall(r"<img src='([^']+)'", report.read_text())
    return [report.parent / s for s in sources]


def test_quick_demo_writes_the_report_with_its_figures(quick_demo):
    out, _ = quick_demo
    report = out / "report.html"
    assert report.is_file()
    images = _images(report)
    assert len(images) >= 10
    assert all(image.is_file() and image.stat().st_size > 1000 for image in images)
    text = report.read_text()
    # Every stage has its section, and the tables of ours-vs-source are there.
    for stage in demo.STAGES:
        assert stage in text
    assert "discrepancy explained" in text
    assert "arm_hand_replay.html" in text
    # Issue 16: a self-contained replay stays <= 10 MB. Baxter's simplified meshes are most of it
    # (44.8 MB with the original COLLADA meshes); the 6 s default run adds about 1 MB of animation.
    replay = out / "arm_hand" / "arm_hand_replay.html"
    assert 1e6 < replay.stat().st_size <= 10e6
    # The campaigns stage ran its small live campaigns and showed the recorded full-size ones.
    assert "recorded full-size montecarlo campaign" in text
    assert "recorded full-size faults campaign" in text


def test_exit_status_matches_the_stage_outcomes(quick_demo):
    out, status = quick_demo
    summary = json.loads((out / "demo.json").read_text())
    statuses = {s["name"]: s["status"] for s in summary["stages"]}
    assert set(statuses) == set(demo.STAGES)
    assert set(statuses.values()) <= {"ok", "not available", "failed"}
    assert status == (1 if "failed" in statuses.values() else 0)
    # The stages whose modules are committed run.
    for name in ("viability_joint", "viability_arm", "kernels", "arm_hand", "hand_model"):
        assert statuses[name] == "ok", name


def test_a_failing_stage_is_reported_not_swallowed(tmp_path, monkeypatch):
    def broken(ctx, config):
        raise RuntimeError("solver SCS returned status 'inaccurate'")

    monkeypatch.setitem(demo.STAGE_FUNCTIONS, "kernels", broken)
    config = demo.DemoConfig(stages=["kernels"])
    result = demo.run_demo(tmp_path, config, quick=True, progress=False)
    assert result.exit_status == 1
    assert result.failed == ["kernels"]
    text = (tmp_path / "report.html").read_text()
    assert "kernels: FAILED" in text
    assert "inaccurate" in text


def test_unknown_stage_is_a_clear_error():
    with pytest.raises(ValueError, match="teleport"):
        demo.DemoConfig(stages=["teleport"])
    assert main(["demo", "--stages", "teleport", "--out", "unused"]) == 2


@pytest.mark.slow
def test_full_demo_succeeds(tmp_path):
    """The whole demo on its embedded defaults (minutes; excluded from the default suite)."""
    assert main(["demo", "--out", str(tmp_path)]) == 0
    assert len(_images(tmp_path / "report.html")) >= 20


def test_the_demo_only_orchestrates():
    """Every stage is a study's section; no study module imports the demo (its stage context and
    number format live in sims/report.py), and the demo imports no study internals but its params
    and sections."""
    from tests.test_layers import import_graph

    graph = import_graph()
    for module, imports in graph.items():
        if not module.startswith("sims.demo"):
            assert not any(i.startswith("sims.demo") for i in imports), module
    packages = {m for m in graph if any(other.startswith(f"{m}.") for other in graph)}
    studies = {i for i in graph["sims.demo.study"] if i not in packages}
    allowed = ("section", "params", "study", "arm", "joint", "common", "config", "report")
    assert all(i.rsplit(".", 1)[-1] in allowed for i in studies), studies
    assert {f"sims.{s}.section" for s in ("hand", "viability", "kernels", "arm_hand")} <= studies
