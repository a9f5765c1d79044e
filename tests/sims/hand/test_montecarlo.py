"""Monte Carlo campaign: reproducible draws, and the Dask cluster gives the process pool's results."""

from __future__ import annotations

import numpy as np
import pytest
from robust_dexterity.sims.hand.gains import nominal_gain
from robust_dexterity.sims.hand.montecarlo import draw_cases, run_monte_carlo

GAINS = {"nominal": nominal_gain()}


def test_draws_are_reproducible_and_inside_the_sets():
    first = draw_cases(5, seed=7, controllers=("a", "b"), duration=1.0)
    again = draw_cases(8, seed=7, controllers=("a", "b"), duration=1.0)
    assert first == again[:10]  # nested: more runs do not change the first ones
    assert len({c.delta for c in first}) == 5
    for case in first:
        assert -0.004 <= case.delta <= 0.005
        assert 0.0365 <= case.initial_pose[1] <= 0.0665
        ic_y = 0.0665 if case.ic == 1 else 0.0365  # drawn around IC1 (even k) or IC2 (odd k)
        assert abs(case.initial_pose[1] - ic_y) <= 0.003 + 1e-12
        assert case.ic == (1 if case.index % 2 == 0 else 2)
    with pytest.raises(ValueError, match="runs"):
        draw_cases(0, seed=0, controllers=("a",), duration=1.0)


def test_dask_local_cluster_equals_process_pool():
    from distributed import Client, LocalCluster

    kwargs = {"seed": 3, "duration": 0.4, "progress": False}
    local = run_monte_carlo(2, GAINS, workers=2, **kwargs)
    with (
        LocalCluster(n_workers=1, processes=False, dashboard_address=None) as cluster,
        Client(cluster) as client,
    ):
        remote = run_monte_carlo(2, GAINS, client=client, **kwargs)
    assert local["backend"] == "process_pool" and remote["backend"] == "dask"
    assert local["rows"] == remote["rows"]
    assert [r["index"] for r in local["rows"]] == [0, 1]
    assert all(r["completed"] for r in local["rows"])
    assert np.isfinite([r["rms_position_error_mm"] for r in local["rows"]]).all()


def test_cli_montecarlo_json(tmp_path, capsys):
    import json

    from robust_dexterity.sims.cli import main

    argv = ["hand", "montecarlo", "--runs", "1", "--controllers", "nominal", "--workers", "1"]
    assert main([*argv, "--duration", "0.3", "--out", str(tmp_path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["backend"] == "serial"
    assert report["summary"]["nominal"]["runs"] == 1
    low, high = report["summary"]["nominal"]["success_ci99"]
    assert 0.0 <= low <= high <= 1.0
    assert report["ic2_statement"]["verdict"] == "not run"  # C^Delta not in this campaign
    assert (tmp_path / "hand" / "montecarlo.json").exists()


def test_scheduler_address_on_loopback_equals_serial_run():
    """The `--scheduler ADDRESS` path: a TCP scheduler on 127.0.0.1 (in-process workers)."""
    from distributed import LocalCluster

    kwargs = {"seed": 1, "duration": 0.3, "progress": False}
    with LocalCluster(
        n_workers=1, processes=False, protocol="tcp://", host="127.0.0.1", dashboard_address=None
    ) as cluster:
        remote = run_monte_carlo(1, GAINS, scheduler=cluster.scheduler_address, **kwargs)
    serial = run_monte_carlo(1, GAINS, workers=1, **kwargs)
    assert remote["scheduler"].startswith("tcp://127.0.0.1:")
    assert remote["rows"] == serial["rows"]


def test_clopper_pearson_interval_and_ic2_verdicts():
    from robust_dexterity.sims.hand.montecarlo import clopper_pearson, ic2_statement

    low, high = clopper_pearson(50, 100)
    assert low < 0.5 < high and high - low < 0.3
    assert clopper_pearson(0, 20)[0] == 0.0 and clopper_pearson(20, 20)[1] == 1.0

    def summary(kept, n):
        return {"delta": {"by_ic": {"IC2": {"runs": n, "grasp_kept_rate": kept / n}}}}

    assert ic2_statement(summary(0, 40))["verdict"] == "reproduced"
    assert ic2_statement(summary(40, 40))["verdict"] == "refuted"
    assert ic2_statement(summary(2, 4))["verdict"] == "inconclusive"


@pytest.mark.slow
def test_full_campaign_of_1000_contact_simulations(tmp_path):
    """The issue's campaign: >= 1000 contact simulations (334 draws x C^Delta, C^Xi_feas, nominal)
    around IC1 and IC2. Hours on 2 cores; run by hand or with `pytest -m slow`."""
    from robust_dexterity.sims.hand.gains import controller_gain

    gains = {name: controller_gain(name, tmp_path)[0] for name in ("delta", "feas", "nominal")}
    report = run_monte_carlo(334, gains, seed=0, duration=4.0, progress=False)
    assert len(report["rows"]) >= 1000
    for name, s in report["summary"].items():
        low, high = s["success_ci99"]
        assert high - low < 0.2, name  # the interval is informative at this size
        assert s["by_ic"]["IC1"]["runs"] == 167 and s["by_ic"]["IC2"]["runs"] == 167
    assert report["ic2_statement"]["verdict"] in ("reproduced", "refuted", "inconclusive")
