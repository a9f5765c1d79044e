"""The robust filter under attack: zero violations on the ideal plant, the attack finds the
non-robust baselines' violations, rows identical on serial, pool and Dask."""

import dataclasses
import json

import numpy as np
import pytest
from robust_dexterity.sims.viability.campaign import (
    KINDS,
    ROBOTS,
    CampaignChunk,
    CampaignParams,
    MultibodyEpisode,
    arm_filter,
    format_table,
    hold_gap,
    multibody_check,
    plan_chunks,
    run_campaign,
    run_chunk,
    run_multibody_episode,
    summarize_multibody,
)


def test_robust_filter_has_no_violation_under_every_attack():
    for robot in ("single-joint", "baxter"):
        for k, kind in enumerate(KINDS):
            row = run_chunk(CampaignChunk(robot, kind, k, 160, seed=5))
            assert row["episodes"] == 160
            assert row["violations"] == 0 and row["kernel_exits"] == 0, row
            assert row["bound_conflicts"] == 0
            assert row["worst_position_margin"] >= -1e-9
            assert row["worst_velocity_margin"] >= -1e-9


@pytest.mark.parametrize("robot", ["panda", "ur5", "kinova"])
def test_each_arm_has_no_violation_under_every_attack_and_the_nominal_filter_has(robot):
    """The arms of models.robots at rdex viability robot's defaults (dt 0.01 s, w_max = min(1/3,
    admissible) a_max, a_max published or derived): 0 violations and 0 kernel exits under every
    kind for the robust filter; the same episodes against the nominal viability bounds violate
    (the velocity-sign adversary and the search), so this zero can fail."""
    robot_params = ROBOTS[robot]()
    assert robot_params.dt == 0.01 and robot_params.steps == 200
    assert robot_params.limits.n_joints == (7 if robot == "panda" else 6)
    for k, kind in enumerate(KINDS):
        row = run_chunk(CampaignChunk(robot, kind, k, 96, seed=5))
        assert row["episodes"] == 96
        assert row["violations"] == 0 and row["kernel_exits"] == 0, row
        assert row["bound_conflicts"] == 0
        assert row["worst_position_margin"] >= -1e-9
        assert row["worst_velocity_margin"] >= -1e-9
    nominal = {
        kind: run_chunk(CampaignChunk(robot, kind, 0, 96, 5, method="viability"))
        for kind in ("sign", "adversarial", "random")
    }
    for kind in ("sign", "adversarial"):
        row = nominal[kind]
        assert row["position_violations"] > 0 and row["worst_position_margin"] < -1e-3, row
    assert (
        nominal["adversarial"]["worst_position_margin"]
        <= nominal["random"]["worst_position_margin"]
    )


def test_the_attack_finds_the_violations_of_the_non_robust_filter():
    """The same episodes against the nominal viability filter (Del Prete et al., w ignored):
    the adversarial search and the velocity-sign adversary push it well beyond its bounds, so the
    campaign's zero for the robust filter is not a campaign that cannot fail."""
    for kind in ("sign", "adversarial"):
        row = run_chunk(CampaignChunk("single-joint", kind, 0, 160, 5, method="viability"))
        assert row["position_violations"] > 0 and row["worst_position_margin"] < -0.1, row
    searched = run_chunk(CampaignChunk("single-joint", "adversarial", 0, 160, 5, "viability"))
    random = run_chunk(CampaignChunk("single-joint", "random", 0, 160, 5, "viability"))
    assert searched["worst_position_margin"] < random["worst_position_margin"]


def test_rows_are_the_same_serial_on_a_pool_and_on_dask():
    from distributed import Client, LocalCluster

    kwargs = {"seed": 2, "robots": ("single-joint", "baxter")}
    serial = run_campaign(episodes=60, workers=1, **kwargs)
    pool = run_campaign(episodes=60, workers=2, **kwargs)
    with (
        LocalCluster(n_workers=1, processes=False, dashboard_address=None) as cluster,
        Client(cluster) as client,
    ):
        dask = run_campaign(episodes=60, client=client, **kwargs)
    assert (serial["backend"], pool["backend"], dask["backend"]) == (
        "serial",
        "process_pool",
        "dask",
    )
    assert serial["rows"] == pool["rows"] == dask["rows"]
    assert len(serial["rows"]) == 12 and sum(r["episodes"] for r in serial["rows"]) > 100
    other = run_campaign(episodes=60, workers=1, robots=("single-joint",), seed=3)
    assert other["rows"] != serial["rows"][:6]


def test_bad_input_is_one_line_before_any_work(tmp_path, capsys):
    from robust_dexterity.sims.cli import main

    with pytest.raises(ValueError, match="--episodes 3 must be an integer >= 6"):
        plan_chunks(("baxter",), 3, 0)
    with pytest.raises(ValueError, match="robot = 'puma'; valid: single-joint, baxter, panda"):
        plan_chunks(("puma",), 60, 0)
    with pytest.raises(ValueError, match="robot = 'ur5,puma'; valid: all or a comma-separated"):
        CampaignParams(robot="ur5,puma")
    assert CampaignParams(robot="ur5, kinova,ur5").robots() == ("ur5", "kinova")
    with pytest.raises(
        ValueError, match=r"'panda' has no multibody check; .*: ur5, kinova, baxter"
    ):
        multibody_check("panda")
    assert main(["viability", "campaign", "--seed", "-1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert (
        err.startswith("rdex viability campaign: error: --seed -1")
        and "must be an integer >= 0" in err
    )


def test_cli_campaign_json(tmp_path, capsys):
    from robust_dexterity.sims.cli import main

    argv = ["viability", "campaign", "--episodes", "60", "--robots", "single-joint"]
    assert (
        main([*argv, "--workers", "1", "--multibody", "0", "--out", str(tmp_path), "--json"]) == 0
    )
    report = json.loads(capsys.readouterr().out)
    (total,) = [r for r in report["table"] if r["kind"] == "all"]
    # 10 per kind; the adversarial search counts whole beams (one search of 8 here).
    assert total["episodes"] == 58 and total["violations"] == 0
    assert (tmp_path / "viability_campaign" / "campaign.json").exists()


def test_a_multibody_run_reports_its_covering_ratio_per_joint_and_flags_an_uncovered_one():
    """A short Kinova run of the multibody check: every joint gets a covering ratio (injected +
    measured gap) / w_max, inside 1 at the check's injected fraction; the same run with the whole
    w_max injected (as rdex viability robot does) is flagged, joint by joint, since any gap
    then overflows w_max."""
    check = dataclasses.replace(multibody_check("kinova"), duration=0.3)
    covered = run_multibody_episode(MultibodyEpisode("kinova", 1, 0, check))
    names = ROBOTS["kinova"]().joint_names
    assert list(covered["covering_ratio"]) == list(names)
    assert 0.5 <= covered["max_covering_ratio"] < 1.0 and covered["uncovered_joints"] == []
    assert covered["steps_in_violation"] == 0 and covered["saturated_joints"] == []
    assert 0.0 < max(covered["effort_ratio"].values()) < 1.0
    full = dataclasses.replace(check, injected_fraction=1.0)
    flagged = run_multibody_episode(MultibodyEpisode("kinova", 1, 0, full))
    assert flagged["max_covering_ratio"] > 1.0
    assert flagged["uncovered_joints"] == [
        j for j in names if flagged["covering_ratio"][j] > 1.0 + 1e-9
    ]
    assert flagged["uncovered_joints"]
    (line,) = summarize_multibody([covered, flagged])
    assert line["runs"] == 2 and line["runs_not_covered"] == 1 and line["runs_beyond_effort"] == 0


@pytest.mark.slow  # ~10 s of Drake simulation per run
def test_multibody_check_with_the_gap_covered_has_no_violation():
    result = run_campaign(("ur5", "kinova", "baxter"), episodes=6, workers=2, multibody_episodes=4)
    assert len(result["multibody"]) == 12
    for row in result["multibody"]:
        assert row["uncovered_joints"] == [] and row["steps_in_violation"] == 0, row
        if row["robot"] != "baxter":  # Baxter's thesis a_max need more than its efforts
            assert row["saturated_joints"] == [], row
    assert "GAP NOT COVERED" not in format_table(result)
    # The pool's rows are the serial ones (the multibody runs are deterministic).
    assert run_multibody_episode(MultibodyEpisode("ur5", 1, 0)) == result["multibody"][1]


def test_the_hold_gap_estimate_predicts_the_measured_gap():
    """The first-order held-torque estimate, computed before any run, bounds the gap a short
    UR5 run of the multibody check measures on every joint, and the summary says so."""
    check = dataclasses.replace(multibody_check("ur5"), duration=0.4)
    estimate = hold_gap("ur5", multibody_check("ur5"), samples=100, starts=1)
    rows = [run_multibody_episode(MultibodyEpisode("ur5", k, 0, check)) for k in (0, 1)]
    names = list(rows[0]["gap"])
    measured = np.array([max(r["gap"][j] for r in rows) for j in names])
    assert np.all(measured <= estimate.gap), (measured, estimate.gap)
    assert measured.max() > 0.05 * estimate.gap.max()  # the runs do exercise the gap
    (line,) = summarize_multibody(rows, {"ur5": estimate})
    assert line["joints_above_estimate"] == []
    assert line["max_measured_over_estimated"] == pytest.approx((measured / estimate.gap).max())
    _, _, w_max = arm_filter("ur5", check.dt)
    predicted = (check.injected_fraction * w_max + estimate.gap) / w_max
    assert line["predicted_covering_ratio"] == pytest.approx(predicted.max())
