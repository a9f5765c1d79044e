"""The demo's campaigns stage (a small live Monte Carlo and faults campaign) and the recorded
full-size campaigns it shows beside them."""

from __future__ import annotations

import dataclasses

import pytest
from robust_dexterity.sims.hand import section
from robust_dexterity.sims.hand.params import CampaignsParams
from robust_dexterity.sims.report import StageContext


def test_campaigns_stage_runs_both_campaigns_and_reports_them(tmp_path):
    defaults = CampaignsParams()
    params = CampaignsParams(
        montecarlo=dataclasses.replace(
            defaults.montecarlo, runs=2, duration=0.6, controllers=["nominal"], workers=1
        ),
        faults=dataclasses.replace(
            defaults.faults, runs=1, duration=0.6, controller="nominal", workers=1
        ),
        recorded=False,
    )
    result = section.campaigns_stage(StageContext(out=tmp_path, quick=True, meshcat=None), params)
    mc_table, faults_table = result.tables[0], result.tables[1]
    # One row per controller and IC, with the runs drawn around each IC in turn.
    assert [row[:3] for row in mc_table.rows] == [["nominal", "IC1", "1"], ["nominal", "IC2", "1"]]
    # One row per fault and the fault-free reference.
    assert [row[0] for row in faults_table.rows] == [
        "none",
        "noise",
        "delay",
        "saturation",
        "friction",
        "contact",
    ]
    assert (tmp_path / "hand" / "demo_montecarlo.json").exists()
    assert (tmp_path / "hand" / "demo_faults.json").exists()
    assert result.figures[0].stat().st_size > 10_000


@pytest.mark.parametrize("name", ["montecarlo", "faults"])
def test_recorded_campaigns_are_full_size_and_summarize_as_recorded(name):
    import gzip
    import json

    from robust_dexterity.sims.common import to_jsonable

    path = section.RECORDED / f"{name}.json.gz"
    if not path.exists():
        pytest.fail(f"the recorded {name} campaign {path.name} is missing")
    data = json.loads(gzip.decompress(path.read_bytes()))
    result = to_jsonable(section.recorded_campaign(name))
    # The summary recomputed from the rows is the one the campaign printed.
    assert result["summary"] == data["summary"]
    if name == "montecarlo":
        assert len(data["rows"]) >= 1000  # issue 12: >= 1000 contact simulations
        assert {"delta", "feas", "nominal"} <= set(data["controllers"])
        assert result["ic2_statement"] == data["ic2_statement"]
    else:
        assert data["runs"] >= 200  # issue 13: >= 200 runs per fault
        assert len(data["first_failure"]) == 6


def test_a_recorded_campaign_at_another_confidence_is_refused():
    import gzip
    import json

    from robust_dexterity.sims.hand import faults

    data = json.loads(gzip.decompress((section.RECORDED / "faults.json.gz").read_bytes()))
    data["confidence"] = 0.9
    with pytest.raises(ValueError, match=r"confidence 0\.9"):
        faults.result_from_json(data)
