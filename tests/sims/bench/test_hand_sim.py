"""Benchmark of the closed-loop hand simulation (``pytest -m bench -s``); numbers are printed."""

import math

import pytest
from robust_dexterity.sims.bench import hand_sim as bench_hand_sim


@pytest.mark.bench
def test_bench_hand_sim_prints_its_numbers():
    results = bench_hand_sim.run(quick=True)
    bench_hand_sim.print_report(results)
    for section in results.values():
        for key, value in section.items():
            assert math.isfinite(value), key
    assert results["closed_loop"]["real_time_factor"] > 0
