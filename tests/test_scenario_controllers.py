"""Controllers of Sec. IV-A: sample sizes, gain files (round trip, reuse, stale files), validation."""

import dataclasses
import json

import numpy as np
import pytest

from synthesis.benchmark_systems import spring_damper_batch
from synthesis.controllers import (
    ControllerGains,
    SynthesisConfig,
    load_gains,
    load_or_synthesize,
    region_outline,
    required_samples,
    save_gains,
    spec_hash,
    validate_gains,
)
from synthesis.dregion import DRegion, ProgramSpec, pole_region_margins, solve_region_program


def test_required_samples():
    config = SynthesisConfig()
    assert required_samples("delta", config)["N"] == 46
    feas = required_samples("feas", config)
    assert (feas["N"], feas["n_decision"], feas["epsilon_a_priori"]) == (112, 40, 0.5)
    opt = required_samples("opt", config)
    assert opt["N"] == 115231  # d = 40; with the paper's d = 39 it is 111724
    assert opt["margin"] == pytest.approx(8.0188 * 0.99**0.25)
    with pytest.raises(ValueError, match="unknown controller"):
        required_samples("lqr", config)


def test_spec_hash_tracks_config_and_model():
    base = spec_hash("feas", SynthesisConfig(), "model-a")
    assert base == spec_hash("feas", SynthesisConfig(), "model-a")
    assert base != spec_hash("opt", SynthesisConfig(), "model-a")
    assert base != spec_hash("feas", SynthesisConfig(region=DRegion(r=8)), "model-a")
    assert base != spec_hash("feas", SynthesisConfig(seed=1), "model-a")
    assert base != spec_hash("feas", SynthesisConfig(), "model-b")


@pytest.fixture(scope="module")
def fixture_gains():
    A, B = spring_damper_batch(20, seed=4)
    sol = solve_region_program(A, B, ProgramSpec())
    meta = {
        "spec_hash": "abc123",
        "N": 20,
        "support_count": 3,
        "epsilon_a_priori": 0.5,
        "epsilon_a_posteriori": 0.4,
        "beta": 1e-3,
        "solver": "clarabel",
        "seed": 4,
    }
    return ControllerGains("feas", sol.gain, sol.P, sol.Y, sol.gamma, meta), (A, B)


def test_gain_file_round_trip(tmp_path, fixture_gains):
    gains, _ = fixture_gains
    path = save_gains(gains, tmp_path)
    assert path == tmp_path / "gains" / "feas.json"
    back = load_gains(path, "abc123")
    np.testing.assert_array_equal(back.gain, gains.gain)
    np.testing.assert_array_equal(back.P, gains.P)
    np.testing.assert_array_equal(back.state_scaling, gains.state_scaling)
    assert back.gamma == gains.gamma
    assert back.metadata == gains.metadata
    with pytest.raises(ValueError, match="made for spec abc123"):
        load_gains(path, "different")


def test_broken_gain_file_is_a_clear_error(tmp_path, fixture_gains):
    gains, _ = fixture_gains
    path = save_gains(gains, tmp_path)
    payload = json.loads(path.read_text())
    payload["gain"] = [[1.0, 2.0]]
    path.write_text(json.dumps(payload))
    with pytest.raises(ValueError, match=r"expected \(3, 6\)"):
        load_gains(path)
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not a valid gain file"):
        load_gains(path)


def test_validation_rates_and_bounds(fixture_gains):
    gains, (A, B) = fixture_gains
    # On its own scenarios the controller violates nothing.
    own = validate_gains(gains, A, B, DRegion())
    assert own["lmi_violation_rate"] == 0 and own["region_exit_rate"] == 0
    assert 0 < own["lmi_violation_upper"] < 0.25
    # On wider fresh systems some violate; the upper bound sits above the empirical rate.
    A2, B2 = spring_damper_batch(2000, seed=99, spread=0.6)
    wide = validate_gains(gains, A2, B2, DRegion())
    assert 0 < wide["lmi_violation_rate"] <= 1
    assert wide["lmi_violation_upper"] > wide["lmi_violation_rate"]
    # Leaving the region implies violating an LMI (the LMIs are sufficient for the region).
    assert wide["region_exit_rate"] <= wide["lmi_violation_rate"]


def test_region_outline_is_the_region_boundary():
    region = DRegion()
    outline = region_outline(region)
    margins = pole_region_margins(outline, region)
    assert (margins.min(axis=1) > -1e-9).all()  # on the closure
    assert (np.abs(margins.min(axis=1)) < 1e-9).all()  # and on its boundary


@pytest.fixture(scope="module")
def hand_out(tmp_path_factory):
    """One output folder for the hand-model tests, so the CLI test reuses the synthesized gains."""
    return tmp_path_factory.mktemp("synth")


def test_load_or_synthesize_reuses_and_regenerates(hand_out):
    """On the hand model, C^Delta at the paper's D-region (r = 7, feasible with the calibration of
    docs/hand.md)."""
    tmp_path = hand_out
    config = SynthesisConfig()
    first = load_or_synthesize("delta", tmp_path, config)
    meta = first.metadata
    assert meta["N"] == 46 and meta["support_count"] >= 1 and meta["certificate"] <= 1e-7
    assert meta["gamma"] < 0 and meta["verification"]["min_pole_margin"] > 0
    again = load_or_synthesize("delta", tmp_path, config)
    assert again.metadata["created_utc"] == meta["created_utc"]  # reused, not re-solved
    np.testing.assert_array_equal(again.gain, first.gain)
    other = dataclasses.replace(config, region=DRegion(r=8.0))
    with pytest.raises(ValueError, match="re-run `rdex synth`"):
        load_gains(
            tmp_path / "gains" / "delta.json", spec_hash("delta", other, meta["model_fingerprint"])
        )


def test_rdex_synth_writes_gains_report_and_pole_plot(hand_out, capsys):
    from sims import cli

    tmp_path = hand_out
    argv = ["synth", "--controller", "delta", "--out", str(tmp_path)]
    argv += ["--validate", "2000", "--no-progress", "--json"]
    assert cli.main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    meta = report["controllers"]["delta"]
    assert meta["N"] == 46 and meta["gamma"] < 0
    (row,) = report["validation"]
    assert row["samples"] == 2000
    assert 0 <= row["region_exit_rate"] <= row["region_exit_upper"] <= 1
    assert (tmp_path / "gains" / "delta.json").exists()
    png = tmp_path / "synth_poles.png"
    assert png.stat().st_size > 10_000
    assert (tmp_path / "synth_report.json").exists()
