"""The scenario-program benchmark runs and reports its numbers (timed, so excluded by default)."""

import pytest
from robust_dexterity.sims.bench import scenario as bench_scenario


@pytest.mark.bench
def test_bench_scenario_small_sizes():
    lines = []
    result = bench_scenario.run((111,), (16607,), hand_end_to_end=(5000,), echo=lines.append)
    row = result["compare"][0]
    assert row["gamma_rel_diff"] < 1e-6  # constraint generation equals the direct solve
    assert row["speedup"] > 0
    full = result["constraint_generation"][0]
    assert full["certificate"] <= 1e-7 and full["support"] >= 1
    assert any("16607" in line for line in lines)
    (hand,) = result["hand_end_to_end"]  # the hand's own program, sampled, solved, certified
    assert hand["N"] == 5000 and hand["gamma"] < 0 and hand["certificate"] <= 1e-7
    assert hand["support"] >= 1 and hand["support_time_s"] > 0  # verified, timed apart
    print("\n".join(lines))
