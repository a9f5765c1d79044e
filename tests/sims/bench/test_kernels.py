"""The kernel benchmark runs and prints its numbers (timed, so excluded by default)."""

import pytest
from robust_dexterity.sims.bench import kernels as bench_kernels


@pytest.mark.bench
def test_bench_kernels_prints_its_numbers(capsys):
    results = bench_kernels.run(quick=True)
    bench_kernels.print_report(results)
    out = capsys.readouterr().out
    assert "certified inner kernel" in out
    assert results["certified_1000_cells_ms"] > 0.0
