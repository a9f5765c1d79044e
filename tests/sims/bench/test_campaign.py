"""Benchmark of the viability campaign (``pytest -m bench -s``): prints the table."""

import pytest
from robust_dexterity.sims.bench import campaign as bench_campaign


@pytest.mark.bench
def test_bench_campaign_prints_its_table(capsys):
    results = bench_campaign.run(quick=True)
    bench_campaign.print_report(results)
    assert all(r["violations"] == 0 for r in results["campaign"]["table"])
    assert results["throughput"]["speedup"] > 0
    assert "adversarial" in capsys.readouterr().out
