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
    loop = results["closed_loop"]
    assert loop["repeats"] == bench_hand_sim.QUICK_REPEATS
    assert 0 < loop["worst_real_time_factor"] <= loop["real_time_factor"]
    assert loop["real_time_factor"] <= loop["best_real_time_factor"]
    # The monitor reads the contact results on every log sample: the replay with it is slower.
    assert results["per_tick_microseconds"]["contact_monitor_in_loop"] > 0
