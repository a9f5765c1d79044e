"""One table of every performance figure of issue 14, with its target and the baseline measured in
the same run (``make bench`` prints it; ``python -m robust_dexterity.sims.bench.summary [--quick]``).

Numbers are printed, never asserted: the machine is shared, so absolute times vary with the load;
the ratios against a baseline of the same run vary much less. ``make demo`` is not run here (time it
with ``/usr/bin/time -v make demo``; target <= 60 s, <= 600 MB).
"""

from __future__ import annotations

import argparse
import sys

from robust_dexterity.sims.bench import hand_sim as bench_hand_sim
from robust_dexterity.sims.bench import scenario as bench_scenario
from robust_dexterity.sims.common import print_json


def rows(scenario: dict, hand_sim: dict) -> list[tuple[str, str, str, str]]:
    """(what, this run, baseline of the same run and ratio, target) per line of the table."""
    out = []
    for row in scenario["compare"]:
        out.append(
            (
                f"N = {row['N']}: constraint generation vs direct solve",
                f"{row['cg']['time_s']:.2f} s",
                f"direct {row['direct']['time_s']:.1f} s: {row['speedup']:.1f}x "
                f"(gamma rel. diff {row['gamma_rel_diff']:.1e})",
                ">= 50x at N = 1000",
            )
        )
    full = scenario["constraint_generation"]
    smallest = full[0] if full else None
    for res in full:
        n = res["N"]
        growth = ""
        if smallest is not None and res is not smallest:
            growth = (
                f"{res['time_s'] / smallest['time_s']:.1f}x the time of N = {smallest['N']} "
                f"for {n / smallest['N']:.0f}x the scenarios"
            )
        target = {111_714: "<= 3 s end to end", 1_000_000: "<= 20 s end to end, <= 1 GB"}
        out.append(
            (
                f"N = {n}: solve + certificate (benchmark systems)",
                f"{res['time_s']:.2f} s, {res['peak_rss_mb']:.0f} MB, certificate "
                f"{res['certificate']:.1e}, {res['rounds']} rounds",
                growth,
                target.get(n, "scaling"),
            )
        )
        if res.get("support_time_s") is not None:
            out.append(
                (
                    f"N = {n}: support verification",
                    f"{res['support_time_s']:.2f} s ({res['support']} support scenarios)",
                    f"{res['support_time_s'] / res['time_s']:.1f}x the solve",
                    "<= 5 s at N = 111714" if n == 111_714 else "",
                )
            )
    hand_target = {111_714: "<= 3 s", 1_000_000: "<= 20 s, <= 1 GB"}
    for res in scenario.get("hand_end_to_end", []):
        out.append(
            (
                f"N = {res['N']}: hand scenarios end to end (sample + solve + certificate)",
                f"{res['time_s']:.1f} s ({res['sampling_s']:.1f} s sampling), "
                f"{res['peak_rss_mb']:.0f} MB, certificate {res['certificate']:.1e}",
                f"solver {res['solver_s']:.1f} s, {res['full_passes']} full passes",
                hand_target.get(res["N"], ""),
            )
        )
        if res.get("support_time_s") is not None:
            out.append(
                (
                    f"N = {res['N']}: hand support verification",
                    f"{res['support_time_s']:.1f} s ({res['support']} support scenarios)",
                    f"{res['support_time_s'] / res['solve_s']:.1f}x the solve",
                    "<= 5 s at N = 111714" if res["N"] == 111_714 else "",
                )
            )
    for res in scenario["hand_sampler"]:
        out.append(
            (
                f"hand sampler, N = {res['N']}",
                f"{res['time_s']:.2f} s, {res['peak_rss_mb']:.0f} MB",
                "",
                "HAND's (sampling part of end to end)",
            )
        )
    loop, ref = hand_sim["closed_loop"], hand_sim["closed_loop_reference_law"]
    plant, replayed = hand_sim["baseline_plant_only"], hand_sim["baseline_replayed_torques"]
    per_tick = hand_sim["per_tick_microseconds"]
    out.append(
        (
            "hand closed loop at 1 kHz: real-time factor",
            f"median {loop['real_time_factor']:.2f} of {loop['repeats']:.0f} "
            f"({loop['worst_real_time_factor']:.2f}-{loop['best_real_time_factor']:.2f}); "
            f"{plant['closed_loop_at_issue_speed']:.2f} at the issue's plant alone "
            f"({plant['issue_plant_alone_real_time_factor']:.1f})",
            f"plant alone {plant['real_time_factor']:.2f} "
            f"({plant['closed_loop_over_baseline']:.2f} of it), on the run's own torques "
            f"{replayed['real_time_factor']:.2f} ({replayed['closed_loop_over_baseline']:.2f}); "
            f"reference law {ref['real_time_factor']:.2f} ({ref['fast_over_reference']:.2f}x)",
            ">= 5",
        )
    )
    out.append(
        (
            "hand closed loop: one 1 ms tick",
            f"{per_tick['closed_loop']:.0f} us: plant {per_tick['plant_step_replayed']:.0f}, "
            f"contact monitor {per_tick['contact_monitor_in_loop']:.0f}, controller, reference "
            f"and logs {per_tick['controller_reference_and_logs']:.0f}",
            "",
            "",
        )
    )
    tick = hand_sim["controller_tick"]
    out.append(
        (
            "controller tick",
            f"{tick['microseconds']:.1f} us",
            f"reference law {tick['reference_law_microseconds']:.1f} us: "
            f"{tick['reference_over_fast']:.1f}x",
            "",
        )
    )
    out.append(("make demo, warm cache", "not run here", "", "<= 60 s, <= 600 MB"))
    return out


def print_table(table: list[tuple[str, str, str, str]], echo=print) -> None:
    header = ("measurement", "this run", "baseline (same run)", "target")
    widths = [max(len(r[k]) for r in [header, *table]) for k in range(4)]
    line = " | ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))
    echo(line)
    echo("-+-".join("-" * w for w in widths))
    for r in table:
        echo(" | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)))


def run(quick: bool = False, echo=print) -> dict:
    if quick:
        scenario = bench_scenario.run(
            (111,), (10_000,), support_up_to=10_000, hand_end_to_end=(10_000,), echo=echo
        )
    else:
        scenario = bench_scenario.run(
            (111, 1000),
            bench_scenario.CG_SIZES,
            support_up_to=111_714,
            hand_end_to_end=bench_scenario.HAND_SIZES,
            echo=echo,
        )
    hand_sim = bench_hand_sim.run(quick=quick)
    return {"scenario": scenario, "hand_sim": hand_sim, "table": rows(scenario, hand_sim)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, 2 s of simulation")
    parser.add_argument("--json", action="store_true", help="print the numbers as JSON")
    args = parser.parse_args(argv)
    echo = (lambda *a: print(*a, file=sys.stderr)) if args.json else print
    results = run(quick=args.quick, echo=echo)
    if args.json:
        print_json(results)
    else:
        print()
        print_table(results["table"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
