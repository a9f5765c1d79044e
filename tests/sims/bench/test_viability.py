"""Benchmark of the Baxter viability bounds and filter (``pytest -m bench -s``); numbers are
printed, not asserted against time budgets."""

import math

import pytest
from robust_dexterity.sims.bench import viability as bench_viability


@pytest.mark.bench
def test_bench_viability_prints_its_numbers():
    results = bench_viability.run(quick=True)
    bench_viability.print_report(results)
    for section in results.values():
        for key, value in section.items():
            if isinstance(value, float):
                assert math.isfinite(value) and value > 0, key
