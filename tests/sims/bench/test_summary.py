"""The summary of every benchmark prints one table with the targets (timed, so excluded by
default); run last by ``pytest -m bench`` (file order)."""

import pytest
from robust_dexterity.sims.bench import summary as bench_summary


@pytest.mark.bench
def test_bench_summary_prints_one_table(capsys):
    results = bench_summary.run(quick=True, echo=lambda *a: None)
    bench_summary.print_table(results["table"])
    out = capsys.readouterr().out
    assert ">= 50x" in out and ">= 5" in out and "certificate" in out
    assert all(res["certificate"] <= 1e-7 for res in results["scenario"]["constraint_generation"])
    with capsys.disabled():
        print("\n" + out)
