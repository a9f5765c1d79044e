"""Controllers of Sec. IV-A: sample sizes, gain files (round trip, reuse, stale files), validation."""

import dataclasses
import json

import numpy as np
import pytest
from robust_dexterity.sims.hand.gains import load_gains, load_or_synthesize, save_gains
from robust_dexterity.synthesis.controllers import (
    SynthesisConfig,
    spec_hash,
)
from robust_dexterity.synthesis.dregion import (
    DRegion,
)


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
    assert meta["N"] == 46 and meta["support_count"] is None and meta["certificate"] <= 1e-7
    assert meta["design_model"] == "implemented"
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
    from robust_dexterity.sims import cli

    tmp_path = hand_out
    argv = ["synth", "--controller", "delta", "--out", str(tmp_path)]
    export = tmp_path / "validation.npz"
    argv += ["--validate", "2000", "--no-progress", "--json", "--export-validation", str(export)]
    assert cli.main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    # The exported arrays reproduce the validation independently: poles of A - B L_c.
    data = np.load(export)
    assert data["A"].shape == (2000, 6, 6) and data["B"].shape == (2000, 6, 3)
    assert data["L_c"].shape == (3, 6) and str(data["design_model"]) == "implemented"
    poles = np.linalg.eigvals(data["A"] - data["B"] @ data["L_c"])
    alpha, r, theta = float(data["alpha"]), float(data["r"]), np.radians(float(data["theta_deg"]))
    inside = (
        (poles.real < -alpha)
        & (np.abs(poles) < r)
        & (np.abs(poles.imag) < -poles.real * np.tan(theta))
    )
    exits = (~inside).any(axis=1).mean()
    assert exits == pytest.approx(report["validation"][0]["region_exit_rate"], abs=1e-12)
    assert poles.real.max() == pytest.approx(report["validation"][0]["max_pole_real"], rel=1e-9)
    meta = report["controllers"]["delta"]
    assert meta["N"] == 46 and meta["gamma"] < 0
    (row,) = report["validation"]
    assert row["samples"] == 2000
    assert 0 <= row["region_exit_rate"] <= row["region_exit_upper"] <= 1
    assert (tmp_path / "gains" / "delta.json").exists()
    png = tmp_path / "synth_poles.png"
    assert png.stat().st_size > 10_000
    assert (tmp_path / "synth_report.json").exists()


@pytest.mark.parametrize("path", ["missing_dir/v.npz", "v.txt"])
def test_unwritable_export_path_is_an_error_before_any_work(tmp_path, capsys, path):
    from robust_dexterity.sims import cli

    argv = ["synth", "--controller", "feas", "--validate", "10", "--out", str(tmp_path)]
    argv += ["--export-validation", str(tmp_path / path)]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "export-validation" in err and path.split("/")[-1] in err
    assert not (tmp_path / "gains").exists()  # nothing was synthesized
