"""Benchmark of the hand's scenario sampler (``pytest -m bench -s``); numbers are printed."""

import pytest
from robust_dexterity.sims.bench import hand as bench_hand


@pytest.mark.bench
def test_bench_hand_prints_its_numbers(capsys):
    results = bench_hand.run(quick=True)
    with capsys.disabled():
        print(results)
    assert results["xi_us_per_scenario"] > 0 and results["speedup_vs_drake"] > 0
