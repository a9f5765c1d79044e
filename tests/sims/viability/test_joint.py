"""``rdex viability joint``: the single-joint study end to end through the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest
from robust_dexterity.sims import cli
from robust_dexterity.sims.viability.joint import (
    JointStudyParams,
    simulate_diagram,
    simulate_loop,
    step_consistency,
    violation_metrics,
)


def _run_json(capsys, *args):
    code = cli.main(["viability", "joint", "--json", "--no-progress", *args])
    assert code == 0
    return json.loads(capsys.readouterr().out)


def test_joint_json_table_robust_has_zero_violations(tmp_path, capsys):
    result = _run_json(capsys, "--out", str(tmp_path), "--steps", "80")
    assert set(result["tables"]) == {"ideal", "multibody"}
    for plant, tables in result["tables"].items():
        _check_tables(tables)
        assert result["diagram_step_consistency"][plant] < 1e-10
    figures = list(result["figures"])
    assert len(figures) == 2 * 6 + 2
    for figure in figures:
        assert (tmp_path / "viability_joint").joinpath(figure.split("/")[-1]).stat().st_size > 5000
    saved = json.loads((tmp_path / "viability_joint" / "single_joint.json").read_text())
    assert saved["tables"] == result["tables"]


def _check_tables(tables):
    assert set(tables) == {"random", "max", "sign"}
    for kind, rows in tables.items():
        assert set(rows) == {"naive", "viability", "robust"}
        robust = rows["robust"]
        assert robust["steps_in_violation"] == 0, kind
        assert robust["max_position_violation"] < 1e-9, kind
        assert robust["max_velocity_violation"] < 1e-9, kind
        assert robust["steps"] == 80
        # It is not trivially safe: it rides the bound.
        assert robust["max_position"] > 1.9, kind
    # The non-robust methods violate under the constant and the velocity-sign disturbances
    # (Figs. 2.8, 2.10), as the thesis reports.
    for kind in ("max", "sign"):
        for method in ("naive", "viability"):
            assert tables[kind][method]["steps_in_violation"] > 0, (kind, method)


def test_joint_single_method_and_disturbance(tmp_path, capsys):
    result = _run_json(
        capsys,
        "--out",
        str(tmp_path),
        "--method",
        "viability",
        "--disturbance",
        "max",
        "--steps",
        "40",
        "--no-figures",
    )
    assert list(result["tables"]) == ["ideal", "multibody"]
    assert list(result["tables"]["ideal"]) == ["max"]
    assert list(result["tables"]["multibody"]["max"]) == ["viability"]
    assert result["figures"] == []


def test_joint_text_output_names_the_figures(tmp_path, capsys):
    code = cli.main(
        [
            "viability",
            "joint",
            "--out",
            str(tmp_path),
            "--steps",
            "20",
            "--no-progress",
            "--disturbance",
            "sign",
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "robust" in text and "steps in violation" in text
    assert "joint_ideal_state_space_sign.png" in text
    assert "joint_multibody_time_sign.png" in text


def test_joint_bad_ratio_is_an_error(tmp_path, capsys):
    code = cli.main(
        ["viability", "joint", "--out", str(tmp_path), "--w-ratio", "0.5", "--no-progress"]
    )
    assert code == 2
    assert "discrete-time condition" in capsys.readouterr().err


@pytest.mark.parametrize(("group", "expected"), [("viability", "joint"), ("demo", "--out")])
def test_help(group, expected, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main([group, "--help"])
    assert exit_info.value.code == 0
    assert expected in capsys.readouterr().out


def test_joint_meshcat_replay(tmp_path, capsys):
    code = cli.main(
        [
            "viability",
            "joint",
            "--out",
            str(tmp_path),
            "--steps",
            "10",
            "--no-progress",
            "--plant",
            "multibody",
            "--method",
            "robust",
            "--disturbance",
            "max",
            "--meshcat",
            "--no-hold",
            "--no-figures",
        ]
    )
    assert code == 0
    replay = tmp_path / "viability_joint" / "joint_max_robust_replay.html"
    assert replay.stat().st_size > 10000
    assert "<html" in replay.read_text()[:2000].lower()
    assert "replay:" in capsys.readouterr().out


@pytest.mark.parametrize("plant", ["ideal", "multibody"])
@pytest.mark.parametrize("kind", ["max", "sign"])
def test_single_joint_diagram_robust_safe_others_violate(kind, plant):
    """The ideal plant, and the one-link MultibodyPlant under the held inverse-dynamics torque
    (exact for a link turning about the vertical)."""
    params = JointStudyParams(steps=60)
    metrics = {}
    for method in ("naive", "viability", "robust"):
        run = simulate_diagram(params, method, kind, plant)
        assert run.plant == plant
        assert step_consistency(run, params) < 1e-10
        metrics[method] = violation_metrics(run, params)
    assert metrics["robust"]["steps_in_violation"] == 0
    assert metrics["robust"]["max_position_violation"] < 1e-9
    assert metrics["robust"]["max_velocity_violation"] < 1e-9
    for method in ("naive", "viability"):
        assert metrics[method]["steps_in_violation"] > 0, method
        assert metrics[method]["max_position_violation"] > 0.1, method


def test_diagram_and_numpy_loop_agree_on_the_smooth_case():
    """Constant +w_max with the robust bounds: no discontinuity is crossed, so the diagram (RK2 on
    the held acceleration) and the closed-form loop coincide to rounding."""
    params = JointStudyParams(steps=40)
    run = simulate_diagram(params, "robust", "max")
    loop = simulate_loop(params, "robust", "max")
    np.testing.assert_allclose(run.q, loop.q, atol=1e-12)
    np.testing.assert_allclose(run.a, loop.a, atol=1e-10)
    assert run.q.max() > 1.9  # it does get close to the bound


def test_typed_result_json_as_before(tmp_path):
    """to_jsonable(JointStudyResult) is the dict run_study built before its result was typed."""
    from robust_dexterity.sims.common import to_jsonable
    from robust_dexterity.sims.viability.joint import run_study

    params = JointStudyParams(steps=5)
    result = run_study(params, ["robust"], ["max"], tmp_path, figures=False, plants=["ideal"])
    payload = to_jsonable(result)
    assert list(payload) == [
        "scenario", "params", "tables", "diagram_step_consistency", "figures", "replays",
    ]  # fmt: skip
    row = result.tables["ideal"]["max"]["robust"]
    run = simulate_diagram(params, "robust", "max", "ideal")
    # The row of before: violation_metrics' dict, in its order.
    assert payload["tables"]["ideal"]["max"]["robust"] == violation_metrics(run, params)
    assert list(payload["tables"]["ideal"]["max"]["robust"]) == list(violation_metrics(run, params))
    assert row.max_position == payload["tables"]["ideal"]["max"]["robust"]["max_position"]
    assert payload["params"]["w_max"] == params.w_max
