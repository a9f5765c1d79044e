"""Benchmark: the exact scenario program by constraint generation against the direct solve.

The programs are solved on perturbed mass-spring-dampers (``synthesis.benchmark_systems``, 6 states,
3 inputs, feasible for the paper's D-region at every size), because at the paper's region the hand
model's Xi program has a common gain only for few scenarios (N = 112, C^Xi_feas: yes; N >= 1000: no,
docs/synthesis.md). The hand's sampler, which the controllers use, is timed separately. Each stage runs in a fresh process so its peak resident memory
is its own.

* direct vs constraint generation at N = 111 and 1000 (the ratio is measured in the same run;
  each method is warmed on 5 scenarios first, so one-time loading is not counted);
* constraint generation alone (solve + certificate) at N = 10^4, 10^5, 111714 and 10^6 (scaling:
  time and peak memory), support verification up to 111714 (two processes, as the hand's), sampling
  timed separately;
* ``--hand N ...``: the hand's C^Xi_feas program end to end at the default synthesis settings
  (lean Xi sampler, balancing, constraint generation, certificate), the figure issue 14's
  targets are about; up to ``--support-up-to`` its support verification is timed apart. Warmed
  on 5 scenarios first (the one-time loading of compiled code, printed apart, like the imports).

Targets (issue 14, 2 cores): direct / constraint generation >= 50x at N = 1000; N = 111714 end to
end <= 3 s; its support verification <= 5 s; N = 10^6 end to end <= 20 s with peak memory <= 1 GB.
``--faster-generation``: every constraint generation with ``FASTER_SETTINGS`` (measured against the
defaults in docs/synthesis.md; not the default, since it moves the designs' gains within the
optimum's face).
Run: ``python -m robust_dexterity.sims.bench.scenario [--sizes ...] [--hand N ...] [--json]``,
``pytest -m bench`` (small sizes) or ``make bench`` (the summary table of every benchmark).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import multiprocessing
import resource
import sys
import time

from robust_dexterity.sims.common import print_json
from robust_dexterity.synthesis.benchmark_systems import spring_damper_batch
from robust_dexterity.synthesis.constraint_generation import (
    FASTER_SETTINGS,
    solve_constraint_generation,
)
from robust_dexterity.synthesis.dregion import DRegion, ProgramSpec, solve_region_program
from robust_dexterity.synthesis.scenarios import sample_scenarios

HAND_SIZES = (111_714, 1_000_000)
# Processes for sampling and the support search: the machines the targets are for have two cores.
WORKERS = 2

COMPARE_SIZES = (111, 1000)
CG_SIZES = (10_000, 100_000, 111_714, 1_000_000)


def _batch(n: int, seed: int = 21):

    t0 = time.perf_counter()
    A, B = spring_damper_batch(n, seed=seed, spread=0.35)
    return A, B, time.perf_counter() - t0


def _sample_hand(n: int) -> dict:

    t0 = time.perf_counter()
    batch = sample_scenarios("xi", n, seed=0)
    out = {"stage": "hand-sampler", "N": n, "time_s": time.perf_counter() - t0}
    out["acceptance_rate"] = batch.acceptance_rate
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def _hand_end_to_end(
    n: int, workers: int = WORKERS, support: bool = False, generation: dict | None = None
) -> dict:
    """C^Xi_feas on n hand scenarios as ``rdex synth --workers 2`` poses it (two sampling
    processes: the machines this targets have two cores). ``support``: the support search too,
    timed apart (``support_time_s``); the end-to-end time excludes it. ``generation``: settings
    for the constraint generation (``FASTER_SETTINGS``), its defaults if None."""
    from robust_dexterity.synthesis.controllers import (
        SynthesisConfig,
        balanced_scenarios,
        program_spec,
    )

    config = SynthesisConfig()
    spec = program_spec("feas", config)
    # One-time loading (the compiled sampler and screen from Numba's cache, the solver's first
    # call), like the imports, before the clock; timed and printed apart.
    t_warm = time.perf_counter()
    warm = sample_scenarios("xi", 5, seed=config.seed, design_model=config.design_model, lean=True)
    solve_constraint_generation(warm.A, warm.B, spec, solver=config.solver, find_support=False)
    warm_up = time.perf_counter() - t_warm
    t0 = time.perf_counter()
    batch = sample_scenarios(
        "xi", n, seed=config.seed, design_model=config.design_model, lean=True, workers=workers
    )
    t1 = time.perf_counter()
    _, A, B = balanced_scenarios("feas", batch, config)  # as synthesize does
    res = solve_constraint_generation(
        A,
        B,
        spec,
        solver=config.solver,
        seed=config.seed,
        find_support=support,
        workers=workers,
        **(generation or {}),
    )
    t2 = time.perf_counter() - res.support_time
    return {
        "stage": "hand",
        "N": n,
        "sampling_workers": workers,
        "warm_up_s": warm_up,
        "sampling_s": t1 - t0,
        "solve_s": t2 - t1,
        "time_s": t2 - t0,
        "support_time_s": res.support_time if support else None,
        "support": int(res.support.size) if support else None,
        "support_extra_sdps": res.support_extra_sdps if support else None,
        "solver_s": res.solve_time,
        "rounds": res.rounds,
        "full_passes": res.full_passes,
        "gamma": res.solution.gamma,
        "certificate": res.certificate,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def _stage(kind: str, n: int, support: bool, generation: dict | None) -> dict:
    """One measurement in this (fresh) process."""

    if kind == "sample":
        return _sample_hand(n)
    if kind == "hand":
        return _hand_end_to_end(n, support=support, generation=generation)
    spec = ProgramSpec(region=DRegion())
    A, B, sampling = _batch(n)
    out = {"stage": kind, "N": n, "sampling_s": sampling}
    # Both methods first run on 5 scenarios, so one-time costs (Clarabel's first call, the
    # compiled screen's load from Numba's cache, about 0.4 s) are not counted as solving.
    if kind == "direct":
        solve_region_program(A[:5], B[:5], spec)
    else:
        solve_constraint_generation(A[:5], B[:5], spec, find_support=False)
    t0 = time.perf_counter()
    if kind == "direct":
        sol = solve_region_program(A, B, spec)
        out.update(time_s=time.perf_counter() - t0, gamma=sol.gamma, solver_s=sol.solve_time)
    else:
        res = solve_constraint_generation(
            A, B, spec, find_support=support, workers=WORKERS, **(generation or {})
        )
        out.update(
            time_s=time.perf_counter() - t0 - res.support_time,
            support_time_s=res.support_time if support else None,
            support=int(res.support.size) if support else None,
            gamma=res.solution.gamma,
            certificate=res.certificate,
            rounds=res.rounds,
            full_passes=res.full_passes,
            working_set=int(res.working_set.size),
            solver_s=res.solve_time,
        )
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def run_stage(kind: str, n: int, support: bool = False, generation: dict | None = None) -> dict:
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
        return pool.submit(_stage, kind, n, support, generation).result()


def _support_note(res: dict) -> str:
    """The support verification of a stage's result, for its echoed line ("" if not run)."""
    if res["support_time_s"] is None:
        return ""
    extra = res.get("support_extra_sdps")
    sdps = "" if extra is None else f", {extra} SDPs beyond one per removal"
    return f"; support verification {res['support_time_s']:.1f} s ({res['support']} support scenarios{sdps})"


def run(
    compare_sizes=COMPARE_SIZES,
    cg_sizes=CG_SIZES,
    *,
    support_up_to: int = 111714,
    hand_sizes=(),
    hand_end_to_end=(),
    generation: dict | None = None,
    echo=print,
) -> dict:
    rows = []
    for n in compare_sizes:
        direct = run_stage("direct", n)
        cg = run_stage("cg", n, generation=generation)
        rel = abs(cg["gamma"] - direct["gamma"]) / abs(direct["gamma"])
        row = {
            "N": n,
            "direct": direct,
            "cg": cg,
            "speedup": direct["time_s"] / cg["time_s"],
            "gamma_rel_diff": rel,
        }
        rows.append(row)
        echo(
            f"N={n}: direct {direct['time_s']:.1f} s ({direct['peak_rss_mb']:.0f} MB), "
            f"constraint generation {cg['time_s']:.1f} s ({cg['peak_rss_mb']:.0f} MB): "
            f"{row['speedup']:.1f}x faster, gamma rel. diff {rel:.1e}"
        )
    full = []
    for n in cg_sizes:
        res = run_stage("cg", n, support=n <= support_up_to, generation=generation)
        full.append(res)
        extra = _support_note(res)
        echo(
            f"N={n}: constraint generation "
            f"{res['time_s']:.1f} s in {res['rounds']} rounds ({res['full_passes']} full passes, "
            f"working set {res['working_set']}, solver {res['solver_s']:.1f} s), certificate "
            f"{res['certificate']:.1e}, peak RSS {res['peak_rss_mb']:.0f} MB{extra}"
        )
    sampler = []
    for n in hand_sizes:
        res = run_stage("sample", n)
        sampler.append(res)
        echo(
            f"hand sampler, N={n}: {res['time_s']:.1f} s, acceptance {res['acceptance_rate']:.3f}, "
            f"peak RSS {res['peak_rss_mb']:.0f} MB"
        )
    hand = []
    for n in hand_end_to_end:
        res = run_stage("hand", n, support=n <= support_up_to, generation=generation)
        hand.append(res)
        extra = _support_note(res)
        echo(
            f"hand C^Xi_feas end to end, N={n}: {res['time_s']:.1f} s (sampling "
            f"{res['sampling_s']:.1f} s, solve + certificate {res['solve_s']:.1f} s of which "
            f"solver {res['solver_s']:.1f} s, {res['full_passes']} full passes), certificate "
            f"{res['certificate']:.1e}, peak RSS {res['peak_rss_mb']:.0f} MB{extra}; one-time "
            f"loading before the clock {res['warm_up_s']:.1f} s"
        )
    return {
        "compare": rows,
        "constraint_generation": full,
        "hand_sampler": sampler,
        "hand_end_to_end": hand,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--compare", type=int, nargs="*", default=list(COMPARE_SIZES))
    parser.add_argument("--sizes", type=int, nargs="*", default=list(CG_SIZES))
    parser.add_argument(
        "--support-up-to",
        type=int,
        default=111714,
        help="verify the support scenarios up to this N (benchmark systems and hand)",
    )
    parser.add_argument(
        "--hand-sizes", type=int, nargs="*", default=[], help="hand sampler sizes (none by default)"
    )
    parser.add_argument(
        "--hand", type=int, nargs="*", default=[], help="hand end-to-end sizes (none by default)"
    )
    parser.add_argument(
        "--faster-generation",
        action="store_true",
        help="constraint generation with FASTER_SETTINGS (5 initial, 5 per round, drop_near 10): "
        "the same optima, but another point of a flat optimal face, so not the default",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    echo = (lambda *a: print(*a, file=sys.stderr)) if args.json else print
    result = run(
        args.compare,
        args.sizes,
        support_up_to=args.support_up_to,
        hand_sizes=args.hand_sizes,
        hand_end_to_end=args.hand,
        generation=FASTER_SETTINGS if args.faster_generation else None,
        echo=echo,
    )
    if args.json:
        print_json(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
