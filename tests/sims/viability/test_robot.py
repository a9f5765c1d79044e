"""``rdex viability robot``: every real arm, joint and Cartesian task, ideal plant violation-free."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from robust_dexterity.models import robots
from robust_dexterity.sims.viability.robot import RobotStudyParams, run_study


@pytest.mark.parametrize("name", robots.ROBOT_NAMES)
@pytest.mark.parametrize("task", ["joint", "cartesian"])
def test_ideal_plant_has_no_violation(name, task, tmp_path):
    params = RobotStudyParams(robot=name, task=task, disturbance="sign", duration=1.0)
    result = run_study(params, ("ideal",), tmp_path, figures=False)
    m = result["plants"]["ideal"]["metrics"]
    assert m["steps_in_violation"] == 0, m
    assert m["max_position_violation"] <= 1e-9


@pytest.mark.parametrize("kind", ["random", "max"])
def test_other_disturbances_on_the_ideal_plant(kind, tmp_path):
    params = RobotStudyParams(robot="ur5", disturbance=kind, duration=1.0)
    result = run_study(params, ("ideal",), tmp_path, figures=False)
    assert result["plants"]["ideal"]["metrics"]["steps_in_violation"] == 0


@pytest.mark.slow
def test_multibody_run_measures_the_gap_and_writes_figures(tmp_path):
    params = RobotStudyParams(robot="panda", duration=0.3)
    result = run_study(params, ("ideal", "multibody"), tmp_path)
    gap = result["plants"]["multibody"]["gap"]
    assert gap["max_per_step"] > 0.0 and len(gap["per_step"]) == 7
    assert len(result["figures"]) == 2 and all((tmp_path / f).exists() for f in result["figures"])


def _rdex(*args):
    return subprocess.run(
        [sys.executable, "-m", "robust_dexterity.sims.cli", "viability", "robot", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.slow
def test_cli_json(tmp_path):
    done = _rdex(
        "--robot",
        "kinova",
        "--plant",
        "ideal",
        "--duration",
        "0.3",
        "--json",
        "--no-figures",
        "--out",
        str(tmp_path),
    )
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["plants"]["ideal"]["metrics"]["steps_in_violation"] == 0


def test_cli_bad_input(tmp_path):
    bad = _rdex(
        "--urdf", str(tmp_path / "missing.urdf"), "--frame", "tool0", "--out", str(tmp_path)
    )
    assert bad.returncode == 2 and "no such file" in bad.stderr
    short = _rdex("--robot", "panda", "--dt", "2.0", "--out", str(tmp_path))
    assert short.returncode == 2 and "shorter dt" in short.stderr
