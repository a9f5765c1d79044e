"""The robust filter under attack: zero violations on the ideal plant, the attack finds the
non-robust baselines' violations, rows identical on serial, pool and Dask."""

import json

import pytest
from robust_dexterity.sims.viability.campaign import (
    KINDS,
    CampaignChunk,
    plan_chunks,
    run_campaign,
    run_chunk,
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
    with pytest.raises(ValueError, match="robot = 'panda'; valid: single-joint, baxter"):
        plan_chunks(("panda",), 60, 0)
    assert main(["viability", "campaign", "--seed", "-1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert (
        err.startswith("rdex viability campaign: error: --seed -1")
        and "must be an integer >= 0" in err
    )


def test_cli_campaign_json(tmp_path, capsys):
    from robust_dexterity.sims.cli import main

    argv = ["viability", "campaign", "--episodes", "60", "--robot", "single-joint"]
    assert (
        main([*argv, "--workers", "1", "--multibody", "0", "--out", str(tmp_path), "--json"]) == 0
    )
    report = json.loads(capsys.readouterr().out)
    (total,) = [r for r in report["table"] if r["kind"] == "all"]
    # 10 per kind; the adversarial search counts whole beams (one search of 8 here).
    assert total["episodes"] == 58 and total["violations"] == 0
    assert (tmp_path / "viability_campaign" / "campaign.json").exists()


@pytest.mark.slow  # ~9 s of Drake simulation per episode
def test_multibody_baxter_with_the_gap_in_w_max_has_no_violation():
    from robust_dexterity.sims.viability.campaign import baxter_multibody

    for row in baxter_multibody(2, seed=0, duration=2.0):
        assert row["steps_in_violation"] == 0, row
        assert row["max_covering_ratio"] <= row["filter_ratio"]
