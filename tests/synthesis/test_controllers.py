import numpy as np
import pytest
from robust_dexterity.synthesis.benchmark_systems import spring_damper_batch
from robust_dexterity.synthesis.controllers import (
    SynthesisConfig,
    required_samples,
    spec_hash,
    synthesize,
    validate_gains,
)
from robust_dexterity.synthesis.dregion import (
    DRegion,
    ProgramSpec,
    RegionInfeasibleError,
    pole_region_margins,
    region_outline,
)
from robust_dexterity.synthesis.scenarios import sample_scenarios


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
    assert spec_hash("feas", SynthesisConfig(design_model="paper"), "model-a") != base
    with pytest.raises(ValueError, match="design_model"):
        SynthesisConfig(design_model="held")
    assert base == spec_hash("feas", SynthesisConfig(), "model-a")
    assert base != spec_hash("opt", SynthesisConfig(), "model-a")
    assert base != spec_hash("feas", SynthesisConfig(region=DRegion(r=8)), "model-a")
    assert base != spec_hash("feas", SynthesisConfig(seed=1), "model-a")
    assert base != spec_hash("feas", SynthesisConfig(), "model-b")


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


def test_max_decay_design_pushes_alpha_and_keeps_the_certificate():
    """Bisection on alpha over C^Xi_feas's scenarios (a truncated N = 8, one step, to stay fast)."""
    from robust_dexterity.synthesis.controllers import synthesize_max_decay

    rows = []
    gains = synthesize_max_decay(SynthesisConfig(samples=8), steps=1, log=rows.append)
    meta = gains.metadata
    assert meta["certificate"] <= 1e-7 and meta["gamma"] < 0
    assert len(rows) == 2 and rows[0]["feasible"]
    assert meta["alpha_max"] == max(r["alpha"] for r in rows if r["feasible"]) >= 0.5
    batch = sample_scenarios("xi", 8, seed=0)
    poles = np.linalg.eigvals(batch.A - batch.B @ gains.gain)
    assert poles.real.max() < -meta["alpha_max"]  # the pushed decay rate holds on its scenarios


def test_opt_at_the_papers_constants_is_refused_before_any_sampling():
    """Theorem 2's margin 7.999 >= r mu = 7: (28) is infeasible whatever the scenarios, so the
    synthesis says so before sampling (it sampled 115 231 scenarios and ran the program before),
    and only then: a margin under r mu is not refused by this argument."""
    with pytest.raises(RegionInfeasibleError, match=r"opt: .*by construction: margin = 7\.99"):
        synthesize("opt", SynthesisConfig())
    assert ProgramSpec(DRegion(r=7.0), 1.0, 6.999).infeasible_by_construction() is None
    assert ProgramSpec(DRegion(r=7.0), 2.0, 7.999).infeasible_by_construction() is None
