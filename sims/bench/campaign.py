"""Benchmark of the viability campaign (issue 13): the table of ``rdex viability campaign`` and
the throughput of the vectorized ideal plant against one episode at a time, measured in the same
run (a ratio; timings on a shared machine are noisy).

Run: ``python -m robust_dexterity.sims.bench.campaign [--quick] [--json]``.
"""

from __future__ import annotations

import sys
import time

from robust_dexterity.sims.common import bench_main
from robust_dexterity.sims.viability.campaign import (
    CampaignChunk,
    format_table,
    run_campaign,
    run_chunk,
)


def bench_throughput(episodes: int = 2000, robot: str = "baxter") -> dict:
    """Episodes per second, vectorized (one chunk) and one at a time (the baseline)."""
    start = time.perf_counter()
    run_chunk(CampaignChunk(robot, "random", 0, episodes, 0))
    vectorized = episodes / (time.perf_counter() - start)
    single = max(1, episodes // 100)
    start = time.perf_counter()
    for k in range(single):
        run_chunk(CampaignChunk(robot, "random", k, 1, 0))
    baseline = single / (time.perf_counter() - start)
    return {
        "robot": robot,
        "vectorized_episodes_per_s": vectorized,
        "one_at_a_time_episodes_per_s": baseline,
        "speedup": vectorized / baseline,
    }


def run(quick: bool = False) -> dict:
    campaign = run_campaign(
        episodes=6_000 if quick else 100_000, workers=None, multibody_episodes=0 if quick else 2
    )
    campaign.pop("rows")
    return {"campaign": campaign, "throughput": bench_throughput(500 if quick else 2000)}


def print_report(results: dict, file=None) -> None:
    file = sys.stdout if file is None else file
    print(format_table(results["campaign"]), file=file)
    t = results["throughput"]
    print(
        f"{t['robot']}: {t['vectorized_episodes_per_s']:.0f} episodes/s vectorized vs "
        f"{t['one_at_a_time_episodes_per_s']:.1f} one at a time: {t['speedup']:.0f}x",
        file=file,
    )


def main(argv=None) -> int:
    return bench_main(
        __doc__.splitlines()[0], run, print_report, argv, quick_help="6000 episodes, no multibody"
    )


if __name__ == "__main__":
    sys.exit(main())
