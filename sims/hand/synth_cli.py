"""``rdex synth``: scenario LMI synthesis of the object-level controllers (paper Sec. III, IV-A/C).

Synthesizes C^Delta, C^Xi_feas and/or C^Xi_opt exactly over all their scenarios (constraint generation),
verifies them, saves gains + metadata to ``<out>/gains/<name>.json`` (reused while the spec is
unchanged), and optionally validates them on fresh samples of Xi with a pole plot.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np
from robust_dexterity.sims.command import Command, add_flag
from robust_dexterity.sims.common import print_json, pyplot, save_figure, write_json
from robust_dexterity.sims.hand.gains import gains_path, load_or_synthesize
from robust_dexterity.sims.hand.params import SynthParams
from robust_dexterity.sims.hand.results import SynthReport
from robust_dexterity.synthesis.controllers import (
    CONTROLLERS,
    required_samples,
    validate_gains,
    validation_batch,
)
from robust_dexterity.synthesis.dregion import SOLVER_NAMES, region_outline
from robust_dexterity.synthesis.hand_dynamics import DESIGN_MODELS
from robust_dexterity.synthesis.scenario_bounds import sample_size, sample_size_optimality


def register(parser) -> None:
    add_flag(
        parser,
        "--controller",
        "controller",
        choices=(*CONTROLLERS, "all"),
        help="which controller (all)",
    )
    add_flag(parser, "--epsilon", "epsilon", type=float, help="Theorem 1 level, in (0, 1) (0.5)")
    add_flag(parser, "--beta", "beta", type=float, help="Theorem 1 confidence, in (0, 1) (1e-3)")
    add_flag(
        parser,
        "--samples",
        "samples",
        type=int,
        help="override N for feas/opt (a truncated run)",
    )
    add_flag(parser, "--solver", "solver", choices=SOLVER_NAMES, help="SDP solver (clarabel)")
    add_flag(parser, "--alpha", "alpha", type=float, help="decay rate of the D-region (0.5)")
    add_flag(parser, "--theta", "theta", type=float, help="sector half-angle, deg (30)")
    add_flag(parser, "--r", "r", type=float, help="disk radius of the D-region (7)")
    add_flag(parser, "--mu", "mu", type=float, help="normalisation bound mu of (27) (1)")
    add_flag(parser, "--seed", "seed", type=int, help="sampling seed of the Xi scenarios (0)")
    add_flag(
        parser,
        "--validate",
        "validate",
        type=int,
        metavar="N",
        help="validate on N fresh Xi samples (independent seed) and plot the poles (0: skip)",
    )
    add_flag(
        parser,
        "--design-model",
        "design_model",
        choices=DESIGN_MODELS,
        help="implemented: law (3) as the loop runs it (default); paper: torques held, eqs. (4)-(10)",
    )
    add_flag(
        parser,
        "--export-validation",
        "export_validation",
        metavar="FILE.npz",
        help="with --validate: write A (N,6,6), B (N,6,3), L_c (3,6) per controller, alpha, r, "
        "theta_deg (closed loop A - B L_c)",
    )
    add_flag(
        parser,
        "--workers",
        "workers",
        type=int,
        help="processes for sampling Xi and for the support search (1); the same scenarios, "
        "support and gains for any number",
    )
    parser.add_argument("--force", action="store_true", help="re-synthesize even if gains match")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _progress_bar(name: str, enabled: bool):
    if not enabled:
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(desc=f"synth {name}", unit="round", file=sys.stderr, leave=False)

    def update(entry: dict) -> None:
        bar.set_postfix(
            working=entry["working_set"],
            gamma=f"{entry['gamma']:.4g}",
            viol=f"{entry['max_violation']:.2g}",
        )
        bar.update(1)

    return update, bar.close


def plot_poles(results: list[dict], region, path, max_points: int = 20000):
    plt = pyplot()
    outline = region_outline(region)
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.fill(outline.real, outline.imag, color="0.85", label="D-region", zorder=0)
    colors = {"delta": "tab:red", "feas": "tab:blue", "opt": "tab:green"}
    for res in results:
        poles = res["poles"].ravel()
        if poles.size > max_points:  # a fixed random subset: a stride would skip conjugates
            pick = np.random.default_rng(0).choice(poles.size, max_points, replace=False)
            poles = poles[pick]
        ax.scatter(
            poles.real,
            poles.imag,
            s=2,
            alpha=0.4,
            color=colors.get(res["controller"]),
            label=f"{res['controller']} ({res['samples']} samples)",
        )
    lim = 1.3 * max(region.r, max(float(np.abs(r["poles"]).max()) for r in results))
    ax.set_xlim(-lim, max(1.0, 0.2 * lim))
    ax.set_ylim(-0.8 * lim, 0.8 * lim)
    ax.axvline(0, color="k", lw=0.5)
    ax.set_xlabel("Re s")
    ax.set_ylabel("Im s")
    ax.set_title("closed-loop poles of A - B L_c over fresh samples of Xi")
    ax.legend(loc="upper left", fontsize=8, markerscale=4)
    fig.tight_layout()
    return save_figure(fig, path)


def check_export_path(path) -> Path:
    """The export file, checked writable before any work (its folder must exist)."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir() or not os.access(folder, os.W_OK) or path.is_dir():
        raise ValueError(f"--export-validation {path}: cannot write there (no writable folder)")
    if path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"--export-validation {path}: the file exists and is not writable")
    return path


def export_validation(path: Path, batch, gains: dict, config) -> Path:
    """Writes the validation arrays in the coordinates the closed loop A - B L_c is formed in
    (the design model's, SI; L_c in SI per controller: ``L_c`` for a single controller, and
    ``L_c_<name>`` for each)."""
    arrays = {
        "A": batch.A,
        "B": batch.B,
        "alpha": config.region.alpha,
        "r": config.region.r,
        "theta_deg": config.region.theta_deg,
        "design_model": config.design_model,
        "controllers": np.array(list(gains)),
    }
    for name, g in gains.items():
        arrays[f"L_c_{name}"] = g.gain
    arrays["L_c"] = next(iter(gains.values())).gain
    np.savez(path, **arrays)
    return path


def sample_size_line(name: str, need: dict) -> str:
    """The formula's N beside the paper's, with the reading used."""

    d = need["n_decision"]
    if name == "feas":
        eps, beta = need["epsilon_a_priori"], need["beta"]
        return (
            f"Theorem 1, eq. (25): eps={eps}, beta={beta}, d={d} -> N={need['N']} "
            f"(d={d - 1} without gamma: {sample_size(eps, beta, d - 1)}; the paper prints 111)"
        )
    args = (need["epsilon_optimality"], need["beta"], need["lipschitz"], need["n_xi"])
    return (
        f"Theorem 2, eq. (29), reading L={args[2]}, eps={args[0]}, beta={args[1]}, n_xi={args[3]}: "
        f"d={d} -> N={need['N']}, d={d - 1} -> N={sample_size_optimality(*args, d - 1)} "
        f"(the paper prints 111714), margin={need['margin']:.4g}"
    )


def _synthesis_time(meta: dict) -> str:
    """'synthesis 9.2 s', or 'cached (synthesized in 9.2 s at <UTC>)' for a reused gain file."""
    if meta.get("cache", {}).get("status") == "reused":
        return f"cached (synthesized in {meta['time_synthesis_s']:.1f} s at {meta['created_utc']})"
    return f"synthesis {meta['time_synthesis_s']:.1f} s"


def run(args) -> int:
    params: SynthParams = args.params
    config = params.config()
    names = CONTROLLERS if params.controller == "all" else (params.controller,)
    export = None
    if params.export_validation is not None:
        export = check_export_path(params.export_validation)
    out = Path(args.out)
    report = SynthReport(controllers={}, config=config.as_dict(), sample_sizes={})
    for name in names:
        if name == "delta":
            continue
        need = required_samples(name, config)
        report.sample_sizes[name] = need
        if not args.json:
            print(sample_size_line(name, need))
    gains = {}
    failed = []
    for name in names:
        update, close = _progress_bar(name, not args.no_progress)
        t0 = time.perf_counter()
        try:
            g = load_or_synthesize(
                name, out, config, force=args.force, progress=update, workers=params.workers
            )
        except (ValueError, RuntimeError) as err:
            if len(names) == 1:
                raise
            # With several controllers, one infeasible program does not hide the others.
            failed.append(name)
            report.controllers[name] = {"error": str(err)}
            print(f"rdex synth: {name}: error: {err}", file=sys.stderr)
            continue
        finally:
            close()
        gains[name] = g
        meta = dict(g.metadata)
        meta["wall_time_s"] = time.perf_counter() - t0
        meta["gain"] = g.gain
        meta["file"] = gains_path(out, name, config)
        report.controllers[name] = meta
        if not args.json:
            print(
                f"{name}: N={meta['N']} (required {meta['N_required']}), gamma*={meta['gamma']:.5g}, "
                f"support {meta['support_count']}, eps a priori {meta['epsilon_a_priori']}, "
                f"a posteriori {meta['epsilon_a_posteriori']}, "
                f"{_synthesis_time(meta)} -> {meta['file']}"
            )
    if params.validate and gains:
        batch = validation_batch(
            params.validate, progress=not args.no_progress, design_model=config.design_model
        )
        results = [validate_gains(g, batch.A, batch.B, config.region) for g in gains.values()]
        if export is not None:
            report.validation_export = export_validation(export, batch, gains, config)
        figure = plot_poles(results, config.region, out / "synth_poles.png")
        report.validation = [{k: v for k, v in r.items() if k != "poles"} for r in results]
        report.validation_figure = figure
        if not args.json:
            for r in report.validation:
                print(
                    f"validate {r['controller']}: LMI violated {r['lmi_violation_rate']:.4g} "
                    f"(CP {r['confidence']:.0%} upper {r['lmi_violation_upper']:.4g}), left region "
                    f"{r['region_exit_rate']:.4g} (upper {r['region_exit_upper']:.4g}); "
                    f"eps a priori {r['epsilon_a_priori']}, a posteriori {r['epsilon_a_posteriori']}"
                )
            print(f"figure: {figure}")
    report.report_file = write_json(out / "synth_report.json", report)
    if args.json:
        print_json(report)
    return 1 if failed else 0


COMMAND = Command(
    help="scenario LMI synthesis of the object-level controllers",
    description=__doc__.splitlines()[0],
    schema=SynthParams,
    register=register,
    run=run,
    uses_gains=True,
)


if __name__ == "__main__":  # pragma: no cover
    sys.exit("run through `rdex synth ...`")
