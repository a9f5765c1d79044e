"""The hand study's report sections (``rdex demo``): the scenario-LMI synthesis, the hand model
and the closed loop, each from its study's params to a :class:`~robust_dexterity.sims.report.Section`."""

from __future__ import annotations

import gzip
import json
import math
import time
from pathlib import Path

from robust_dexterity.models.hand import set_hand_state
from robust_dexterity.sims.common import output_dir, save_replay, write_json
from robust_dexterity.sims.hand import faults as faults_study
from robust_dexterity.sims.hand import montecarlo as montecarlo_study
from robust_dexterity.sims.hand.figures import montecarlo_figure, run_figures
from robust_dexterity.sims.hand.gains import load_or_synthesize
from robust_dexterity.sims.hand.params import CampaignsParams, ClosedLoopParams, HandModelParams
from robust_dexterity.sims.hand.results import FiguresResult, MonteCarloResult
from robust_dexterity.sims.hand.scene import (
    build_hand_scene,
    grasp_path,
    hand_info,
    write_grasp_figure,
)
from robust_dexterity.sims.report import Comparison, Section, StageContext, Table, fmt
from robust_dexterity.synthesis.controllers import CONTROLLERS, SynthesisConfig
from robust_dexterity.synthesis.dregion import RegionInfeasibleError
from robust_dexterity.synthesis.scenario_bounds import sample_size, sample_size_optimality


def synthesis_stage(ctx: StageContext, samples: int | None) -> Section:
    """The three controllers (cached gains reused), their table and the sample-size comparisons."""

    # Gains are cached as <out>/gains/<name>.json and reused while their spec hash matches.
    rows, summary = [], {}
    config = SynthesisConfig(samples=samples)
    infeasible_by_construction = []
    for name in CONTROLLERS:
        t0 = time.perf_counter()
        try:
            gains = load_or_synthesize(name, ctx.out, config)
        except RegionInfeasibleError as err:
            if name != "opt":
                raise
            # (28) needs Theorem 2's margin below r mu, which the paper's constants exceed for
            # any model (docs/synthesis.md): a finding reported as such, not a failed stage.
            summary[name] = {"infeasible": str(err)}
            infeasible_by_construction.append(name)
            rows.append([name, *(["infeasible"] + ["-"] * 7), f"{time.perf_counter() - t0:.1f}"])
            continue
        meta = gains.metadata
        summary[name] = {k: v for k, v in meta.items() if k not in ("support", "config")}
        rows.append(
            [
                name,
                fmt(meta.get("N")),
                fmt(meta.get("N_required")),
                fmt(meta.get("support_count")),
                fmt(meta.get("epsilon_a_priori")),
                fmt(meta.get("epsilon_a_posteriori")),
                fmt(meta.get("gamma")),
                fmt(meta.get("solver")),
                "cached"  # a reused gain file: no synthesis ran in this run
                if meta.get("cache", {}).get("status") == "reused"
                else fmt(meta.get("time_synthesis_s"), 3),
                f"{time.perf_counter() - t0:.1f}",
            ]
        )
    folder = output_dir(ctx.out, "synthesis")
    write_json(folder / "demo_synthesis.json", summary)
    section = Section(
        "Scenario-LMI controllers (paper Sec. III, IV-A)",
        "C^Delta (grid over Delta), C^Xi_feas (N from Theorem 1) and C^Xi_opt (the program (28) "
        "with the N Theorem 2 asks for), solved exactly by constraint generation "
        "(docs/synthesis.md). Gains are cached under gains/ and reused while the spec is "
        "unchanged; 'this run' is the time including the cache look-up.",
    )
    section.tables.append(
        Table(
            [
                "controller",
                "N",
                "N required",
                "support",
                "eps a priori",
                "eps a posteriori",
                "gamma",
                "solver",
                "synthesis [s]",
                "this run [s]",
            ],
            rows,
        )
    )
    section.comparisons += _sample_size_comparisons()
    if infeasible_by_construction:
        section.comparisons.append(
            Comparison(
                "C^Xi_opt, program (28) at the paper's constants",
                "infeasible: " + summary["opt"]["infeasible"],
                "a controller (Figs. 2-6)",
                "(28) needs Theorem 2's margin L eps^(1/n_xi) = 8.0188 * 0.99^(1/4) = 7.999 below "
                "r mu = 7 mu, and Lemma 1's L grows with mu, so no model, sample or solver makes "
                "it feasible (docs/synthesis.md); the closed loop compares C^Delta with C^Xi_feas",
            )
        )
    section.figures += sorted(folder.glob("*.png"))
    return section


def _sample_size_comparisons() -> list[Comparison]:
    n = sample_size(0.5, 1e-3, 39)
    comparisons = [
        Comparison(
            "sample size N, eq. (25), epsilon 0.5, beta 1e-3, d = 39",
            fmt(n),
            "111",
            "eq. (25) evaluated exactly gives 110; the paper prints 111 (a rounding up or an "
            "off-by-one in its evaluation)"
            if n == 110
            else "",
        ),
    ]
    n_opt = sample_size_optimality(0.99, 0.99, 8.0188, 4, 39)
    comparisons.append(
        Comparison(
            "Theorem 2 sample size, epsilon 0.99, beta 0.99, L = 8.0188, n_xi = 4, d = 39",
            fmt(n_opt),
            "111714",
            "no reading of Theorem 2 reproduces the paper's number exactly; this is the "
            "nearest (L = L_xi2, beta = 0.99). C^Xi_opt above uses the full N, not the "
            "paper's truncated 16607",
        )
    )
    return comparisons


def hand_model_stage(ctx: StageContext, p: HandModelParams) -> Section:
    """The hand's numbers against the paper's, its figure and the grasps' replay."""
    folder = output_dir(ctx.out, "hand")
    info = hand_info(
        lipschitz_samples=p.lipschitz_samples, acceptance_samples=p.acceptance_samples, seed=p.seed
    )
    write_json(folder / "hand_info.json", info)
    section = Section(
        "Planar two-finger hand: model, grasp map, object-level linearization (paper Sec. II)",
        "Geometry solved so that IC1 and IC2 are grasps of the same hand with the same contact "
        "points (models/README.md). Lipschitz constants of xi -> A, B over Xi by sampled Jacobian "
        f"norms ({info.lipschitz['paper'].samples} samples, safety factor "
        f"{info.lipschitz['paper'].safety_factor}), in the paper's units.",
    )
    paper = list(info.paper_L_xi)
    ours = list(info.lemma1_paper_units_mu1_theta30.L_1_L_2_L_3)
    for i, (mine, theirs) in enumerate(zip(ours, paper, strict=True)):
        section.comparisons.append(
            Comparison(
                f"Lemma 1 constant L_{i + 1} (mu = 1, theta = 30 deg, paper units) vs L_xi{i + 1}",
                fmt(float(mine)),
                fmt(float(theirs)),
                "cannot match: the paper gives neither its inertias, its mu nor the norm on xi; "
                "its three values also contradict its own Lemma 1, which fixes "
                "L_1 : L_2 : L_3 = 2 : 1 : 2.73 at theta = 30 deg (docs/hand.md)",
            )
        )
    lip = info.lipschitz["paper"]
    section.tables.append(
        Table(
            ["L_A", "L_A of A_tilde", "L_B", "samples"],
            [[fmt(lip.L_A), fmt(lip.L_A_tilde), fmt(lip.L_B), fmt(lip.samples)]],
            "sampled Lipschitz constants of xi -> A, B over Xi (paper units)",
        )
    )
    sets = info.sets
    section.tables.append(
        Table(
            ["quantity", "value"],
            [
                [
                    "Xi acceptance rate (poses whose q lies in the paper's box)",
                    fmt(sets.xi_acceptance_rate),
                ],
                ["Delta grid points (C^Delta)", fmt(sets.delta_grid_points)],
                [
                    "eigenvalues of A at the equilibrium",
                    ", ".join(
                        f"{re:.4g}{im:+.4g}j" for re, im in info.at_equilibrium.eig_A_real_imag
                    ),
                ],
            ],
        )
    )
    section.figures.append(write_grasp_figure(folder / "hand_grasps.png"))
    if p.replay and ctx.meshcat is not None:
        meshcat = ctx.meshcat
        meshcat.Delete()
        # The hand lies in the world x-y plane: Meshcat's default camera sees it edge-on.
        meshcat.SetCameraPose(camera_in_world=[0.0, -0.12, 0.3], target_in_world=[-0.02, 0.03, 0.0])
        diagram, plant, handles, visualizer = build_hand_scene(meshcat)
        context = diagram.CreateDefaultContext()
        plant_context = plant.GetMyMutableContextFromRoot(context)
        visualizer.StartRecording()
        for k, (pose, joints) in enumerate(zip(*grasp_path(), strict=True)):
            context.SetTime(k / 30.0)
            set_hand_state(plant, plant_context, handles, joints, pose)
            diagram.ForcedPublish(context)
        visualizer.StopRecording()
        visualizer.PublishRecording()
        section.links.append(
            (
                "Meshcat replay: the grasps from IC1 to IC2",
                save_replay(meshcat, folder / "hand_show.html"),
            )
        )
        visualizer.DeleteRecording()
    return section


_CLOSED_LOOP_KEYS = (
    "rms_position_error_mm",
    "rms_angle_error_deg",
    "settling_time_after_move_s",
    "max_cone_ratio",
    "grasp_kept",
)


def closed_loop_stage(ctx: StageContext, p: ClosedLoopParams) -> Section:
    """Figs. 2-6 and the closed-loop metrics against the paper's claims. It reads the gains the
    synthesis stage cached under <out>/gains and writes <out>/hand."""
    result = run_figures(
        ctx.out, duration=p.duration, controllers=tuple(p.controllers), progress=False
    )
    folder = output_dir(ctx.out, "hand")
    write_json(folder / "demo_hand_closed_loop.json", result)
    return closed_loop_section(result, folder)


def closed_loop_section(result: FiguresResult, folder: Path) -> Section:
    """The closed-loop section from ``run_figures``' summary (``folder``: its replays)."""
    section = Section(
        "Closed-loop in-hand manipulation (paper Sec. IV-D, Figs. 2-6)",
        "The paper reports that at IC2 C^Delta loses stability, C^Xi_opt tracks best, and the "
        "contact forces stay in the friction cones. Our simulation's numbers follow.",
    )
    metrics = {name: entry.by_ic() for name, entry in result.metrics.items()}
    rows, ic2 = [], {}
    for name, by_ic in metrics.items():
        for ic, entry in by_ic.items():
            rows.append([name, ic, *(fmt(entry.get(k)) for k in _CLOSED_LOOP_KEYS)])
            if ic == "ic2":
                ic2[name] = entry
    if rows:
        section.tables.append(Table(["controller", "initial condition", *_CLOSED_LOOP_KEYS], rows))
    if "delta" in ic2:
        e = ic2["delta"]
        section.comparisons.append(
            Comparison(
                "C^Delta at IC2",
                f"grasp kept: {fmt(e.get('grasp_kept'))}, "
                f"RMS {fmt(e.get('rms_position_error_mm'))} mm",
                "loses stability",
                ""
                if not e.get("grasp_kept")
                else "our plant (geometry, inertias and contact model chosen where the paper "
                "gives none) keeps C^Delta stable at IC2",
            )
        )
    finite = {
        n: e["rms_position_error_mm"]
        for n, e in ic2.items()
        if isinstance(e.get("rms_position_error_mm"), float)
        and math.isfinite(e["rms_position_error_mm"])
    }
    if finite:
        best = min(finite, key=finite.get)
        section.comparisons.append(
            Comparison(
                "best tracking at IC2 (lowest RMS position error)",
                best,
                "opt (C^Xi_opt)",
                "" if best == "opt" else "see the tracking figures of this section",
            )
        )
    ratios = [
        e.get("max_cone_ratio")
        for by_ic in metrics.values()
        for e in by_ic.values()
        if isinstance(e.get("max_cone_ratio"), float)
    ]
    if ratios:
        section.comparisons.append(
            Comparison(
                "largest |f_t| / (mu f_n) over all runs (<= 1: inside the cones)",
                fmt(max(ratios)),
                "inside the cones",
                "" if max(ratios) <= 1.0 else "some contact slid: see the cone figures",
            )
        )
    if result.skipped_controllers:
        section.text += "\n\nControllers without gains (synthesis failed): " + "; ".join(
            f"{k}: {v}" for k, v in result.skipped_controllers.items()
        )
    section.figures += [Path(f) for f in result.figures.values()]
    section.links += [(f"replay {p.stem}", p) for p in sorted(folder.glob("closed_loop*.html"))]
    return section


# ---- campaigns: Monte Carlo and faults ---------------------------------------------------------

# Full-size campaigns of record (their JSON, gzipped), written by the commands named in
# RECORDED_COMMANDS and read back by the same code that summarizes a live run.
RECORDED = Path(__file__).resolve().parent / "recorded"
RECORDED_COMMANDS = {
    "montecarlo": "rdex hand montecarlo --runs 334 --controllers delta feas nominal "
    "feas_max_decay --workers 2",
    "faults": "rdex hand faults --runs 200 --workers 2",
}


def recorded_campaign(name: str):
    """The recorded full-size campaign ``name`` ("montecarlo" or "faults"), typed, or None."""
    path = RECORDED / f"{name}.json.gz"
    if not path.is_file():
        return None
    data = json.loads(gzip.decompress(path.read_bytes()))
    study = montecarlo_study if name == "montecarlo" else faults_study
    return study.result_from_json(data)


def montecarlo_section(result: MonteCarloResult, title: str, figure: Path) -> Section:
    """The campaign's rates (99 % Clopper-Pearson), RMS statistics per controller and IC, the
    paper's IC2 statement judged on it, and its figure."""
    rows = []
    for name, summary in result.summary.items():
        for ic, rates in summary.by_ic.items():
            low, high = rates.success_ci99
            glow, ghigh = rates.grasp_kept_ci99
            rms = rates.rms_position_error_mm
            rows.append(
                [
                    name,
                    ic,
                    str(rates.runs),
                    f"{rates.success_rate:.1%} [{low:.1%}, {high:.1%}]",
                    f"{rates.grasp_kept_rate:.1%} [{glow:.1%}, {ghigh:.1%}]",
                    "-" if rms is None else f"{rms.median:.2f} / {rms.p95:.2f} / {rms.max:.2f}",
                ]
            )
    section = Section(
        title,
        f"{result.runs} draws of (delta on Delta, x_o0 around IC1 or IC2 in turn), each simulated "
        f"with every controller for {result.duration_s:g} s on the contact plant "
        f"({len(result.rows)} simulations, {result.backend}); success = grasp kept, slip <= 2 mm, "
        "RMS errors <= 5 mm and 5 deg (docs/closed_loop.md).",
    )
    section.tables.append(
        Table(
            [
                "controller",
                "around",
                "runs",
                "success [99 % CI]",
                "grasp kept [99 % CI]",
                "RMS error median / p95 / max [mm]",
            ],
            rows,
        )
    )
    statement = result.ic2_statement
    if statement is not None and statement.verdict != "not run":
        low, high = statement.ic2_grasp_lost_ci99
        section.comparisons.append(
            Comparison(
                "C^Delta at IC2: share of runs that lose the grasp [99 % CI]",
                f"{statement.ic2_grasp_lost} of {statement.ic2_runs} [{low:.1%}, {high:.1%}]: "
                f"{statement.verdict}",
                "loses stability",
                ""
                if statement.verdict == "reproduced"
                else "the implemented-law design keeps C^Delta's closed-loop poles inside the "
                "region along these runs (docs/closed_loop.md), so our plant does not lose the "
                "grasp at IC2",
            )
        )
    section.figures.append(montecarlo_figure(result, figure))
    return section


def campaigns_stage(ctx: StageContext, p: CampaignsParams) -> Section:
    """A small live Monte Carlo and faults campaign, and the recorded full-size ones."""
    folder = output_dir(ctx.out, "hand")
    live = montecarlo_study.run_from_params(p.montecarlo, ctx.out, progress=False)
    write_json(folder / "demo_montecarlo.json", live)
    live_faults = faults_study.run_from_params(p.faults, ctx.out, progress=False)
    write_json(folder / "demo_faults.json", live_faults)

    section = montecarlo_section(
        live, "Monte Carlo and faults (this run, small)", folder / "demo_montecarlo.png"
    )
    section.text += (
        " This run's campaigns are small so the demo stays short; the full-size ones of record "
        "follow when recorded (set campaigns.montecarlo.runs and campaigns.faults.runs to rerun "
        "them here)."
    )
    faults_section = faults_study.report_section(live_faults)
    section.text += "\n\n" + faults_section.text
    section.tables += faults_section.tables
    if p.recorded:
        for name in ("montecarlo", "faults"):
            recorded = recorded_campaign(name)
            if recorded is None:
                continue
            if name == "montecarlo":
                full = montecarlo_section(recorded, "", folder / "recorded_montecarlo.png")
            else:
                full = faults_study.report_section(recorded)
            label = f"recorded full-size {name} campaign"
            section.text += f"\n\nThe {label} (`{RECORDED_COMMANDS[name]}`): {full.text}"
            for table in full.tables:
                table.caption = f"{label} {table.caption}".strip()
            section.tables += full.tables
            section.comparisons += full.comparisons
            section.figures += full.figures
    return section
