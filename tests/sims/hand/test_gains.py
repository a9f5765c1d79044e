"""Controllers of Sec. IV-A: sample sizes, gain files (round trip, reuse, stale files), validation."""

import dataclasses
import json

import numpy as np
import pytest
from robust_dexterity.sims.hand.gains import gains_path, load_gains, load_or_synthesize, save_gains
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


# ---- the cache under races, custom specs and hand edits (issue 13) ------------------------------

_WRITER = """
import sys
import numpy as np
from robust_dexterity.sims.hand.gains import save_gains
from robust_dexterity.synthesis.controllers import ControllerGains

out, n = sys.argv[1], int(sys.argv[2])
rng = np.random.default_rng(0)
print("ready", flush=True)
for k in range(n):
    big = {"pad": rng.standard_normal(2000).tolist(), "k": k}  # ~50 kB: writes take a while
    g = ControllerGains("feas", rng.standard_normal((3, 6)), np.eye(6), np.zeros((3, 6)), -1.0, big)
    save_gains(g, out)
"""


def test_gain_file_writes_are_atomic_under_a_racing_reader(tmp_path):
    """A real second process rewrites the gain file as fast as it can while this one reads it:
    every read is a whole, valid file (the old one or the new one)."""
    import subprocess
    import sys
    import time

    path = tmp_path / "gains" / "feas.json"
    writer = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(tmp_path), "60"],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert writer.stdout.readline().strip() == "ready"
    reads, seen = 0, set()
    deadline = time.monotonic() + 60
    while (writer.poll() is None or reads == 0) and time.monotonic() < deadline:
        try:
            text = path.read_text()
        except FileNotFoundError:
            continue  # before the first replace
        reads += 1
        back = load_gains(path)  # raises on an empty or partial file
        seen.add(back.metadata["k"])
        assert len(back.metadata["pad"]) == 2000 and text.endswith("}\n")
    assert writer.wait() == 0
    assert reads > 20 and len(seen) > 5, (reads, len(seen))
    assert [p.name for p in path.parent.iterdir()] == ["feas.json"]  # no temporary left behind


def test_custom_spec_is_kept_beside_the_default_and_reuse_is_reported(hand_out, tmp_path, capsys):
    """A custom-spec file lives at gains/<name>-<spec_hash>.json; a default-spec command in the
    same --out reuses gains/<name>.json and leaves it alone (no synthesis beyond the module's)."""
    import shutil

    default = SynthesisConfig()
    custom = dataclasses.replace(default, region=DRegion(alpha=0.3))
    gains = load_or_synthesize("delta", hand_out, default)
    shutil.copytree(hand_out / "gains", tmp_path / "gains")
    custom_path = gains_path(tmp_path, "delta", custom)
    assert (
        custom_path.name
        == f"delta-{spec_hash('delta', custom, gains.metadata['model_fingerprint'])}.json"
    )
    assert gains_path(tmp_path, "delta") == gains_path(tmp_path, "delta", default)
    assert save_gains(gains, tmp_path, custom) == custom_path
    before = custom_path.read_bytes()
    capsys.readouterr()
    again = load_or_synthesize("delta", tmp_path, default)  # a default-spec command
    assert again.metadata["cache"] == {
        "status": "reused",
        "file": str(tmp_path / "gains" / "delta.json"),
        "reason": None,
    }
    assert capsys.readouterr().err == f"gains delta: reused {tmp_path / 'gains' / 'delta.json'}\n"
    assert custom_path.read_bytes() == before  # the custom spec's file survives
    assert "cache" not in json.loads(custom_path.read_text())["metadata"]


def _edited_copies(hand_out, tmp_path):
    """The module's C^Delta file copied to tmp_path, and two hand edits that keep its hash."""
    import shutil

    load_or_synthesize("delta", hand_out, SynthesisConfig(), log=None)
    shutil.copytree(hand_out / "gains", tmp_path / "gains", dirs_exist_ok=True)
    path = tmp_path / "gains" / "delta.json"
    good = json.loads(path.read_text())
    scaled = dict(good, gain=(np.array(good["gain"]) * 1.1).tolist())
    # P, Y, gain consistent with each other but not a solution: P = I, Y = 0 (the open loop).
    forged = dict(good, P=np.eye(6).tolist(), Y=np.zeros((3, 6)).tolist())
    forged["gain"] = np.zeros((3, 6)).tolist()
    return path, good, scaled, forged


def test_hand_edited_gain_is_refused(hand_out, tmp_path):
    from robust_dexterity.sims.hand.gains import check_gains, load_gain_file

    path, _, scaled, forged = _edited_copies(hand_out, tmp_path)
    check_gains(load_gains(path), SynthesisConfig(), path)  # the real file passes
    path.write_text(json.dumps(scaled))
    with pytest.raises(ValueError, match=r"differs from Y P\^-1 by"):
        load_gain_file(path, "delta")
    path.write_text(json.dumps(forged))
    with pytest.raises(ValueError, match="break their LMIs on the 46 scenarios"):
        load_gain_file(path, "delta")


@pytest.mark.slow  # three syntheses of C^Delta (~25 s each on 2 loaded cores)
def test_rejected_or_stale_gain_is_regenerated_with_a_message(hand_out, tmp_path, capsys):
    from robust_dexterity.sims.hand.gains import check_gains

    config = SynthesisConfig()
    path, good, scaled, forged = _edited_copies(hand_out, tmp_path)
    for edit in (scaled, forged):
        path.write_text(json.dumps(edit))
        capsys.readouterr()
        regenerated = load_or_synthesize("delta", tmp_path, config)
        assert capsys.readouterr().err.startswith(f"gains delta: regenerated {path} (rejected: ")
        assert regenerated.metadata["cache"]["status"] == "regenerated"
        check_gains(load_gains(path), config, path)  # whole and valid again
        np.testing.assert_allclose(load_gains(path).gain, good["gain"], rtol=1e-5, atol=1e-8)
    stale = dict(good, metadata=dict(good["metadata"], spec_hash="0" * 16))
    path.write_text(json.dumps(stale))
    load_or_synthesize("delta", tmp_path, config)
    assert "(stale spec: gain file" in capsys.readouterr().err
    # A real custom synthesis next to it, then the default again: both files kept.
    custom = dataclasses.replace(config, region=DRegion(alpha=0.3))
    mine = load_or_synthesize("delta", tmp_path, custom)
    assert mine.metadata["cache"]["status"] == "synthesized"
    load_or_synthesize("delta", tmp_path, config)
    assert load_or_synthesize("delta", tmp_path, custom).metadata["cache"]["status"] == "reused"


def test_synth_reports_a_cache_hit_as_cached(hand_out, capsys):
    from robust_dexterity.sims import cli

    load_or_synthesize("delta", hand_out, SynthesisConfig())
    capsys.readouterr()
    argv = ["synth", "--controller", "delta", "--out", str(hand_out), "--no-progress"]
    assert cli.main(argv) == 0
    captured = capsys.readouterr()
    assert "cached (synthesized in" in captured.out and "synthesis " not in captured.out
    assert f"gains delta: reused {hand_out / 'gains' / 'delta.json'}" in captured.err


def test_max_decay_gain_is_cached_in_the_region_it_reached(tmp_path, capsys):
    """The max-decay design (a truncated N = 8) is synthesized once, then reused from its own file
    (not feas.json), checked in its reached region: a gain that breaks that region's LMIs is
    synthesized again."""
    from robust_dexterity.sims.hand.gains import MAX_DECAY, controller_gain

    config = SynthesisConfig(samples=8)
    first = load_or_synthesize(MAX_DECAY, tmp_path, config)
    path = gains_path(tmp_path, MAX_DECAY, config)
    assert first.metadata["cache"] == {"status": "synthesized", "file": str(path), "reason": None}
    assert path.name.startswith("feas_max_decay-") and [p.name for p in path.parent.iterdir()] == [
        path.name
    ]
    assert first.metadata["alpha_max"] > config.region.alpha
    capsys.readouterr()
    gain, description = controller_gain(MAX_DECAY, tmp_path, config)
    assert capsys.readouterr().err == f"gains {MAX_DECAY}: reused {path}\n"
    np.testing.assert_array_equal(gain, first.gain)
    assert description["alpha_max"] == first.metadata["alpha_max"] and "cache" not in description
    # Claiming a faster decay than the gain reaches fails the check, and the design is redone.
    payload = json.loads(path.read_text())
    payload["metadata"]["region"]["alpha"] = 2.0 * first.metadata["alpha_max"]
    path.write_text(json.dumps(payload))
    again = load_or_synthesize(MAX_DECAY, tmp_path, config)
    assert again.metadata["cache"]["status"] == "regenerated"
    assert "break their LMIs" in again.metadata["cache"]["reason"]
    np.testing.assert_array_equal(again.gain, first.gain)  # deterministic
