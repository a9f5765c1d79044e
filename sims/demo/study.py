"""``rdex demo``: both methods end to end, one report.

Stages, in order (each a function returning a report :class:`~sims.report.Section`):

1. ``synthesis``: the scenario-LMI controllers of paper Sec. IV-A (issue 4's
   ``synthesis.controllers.load_or_synthesize``, gains cached under ``out/``).
2. ``hand_model``: the hand's geometry, linearization and Lipschitz constants against the paper,
   its figure and a Meshcat replay of the grasps (``sims.hand_cli``).
3. ``hand_closed_loop``: the paper's closed-loop simulations (issue 6's
   ``sims.hand_closed_loop.run_figures``, what its ``run_all`` runs).
4. ``viability_joint``: the single joint of thesis Sec. 2.4.1 (``sims.viability_joint``).
5. ``viability_arm``: Baxter in joint and Cartesian space on the ideal and the multibody plant
   (``sims.viability_arm``).
6. ``kernels``: viability kernels under torque limits, thesis chapter 3 (``sims.kernel_cli``).
7. ``arm_hand``: Baxter carrying the hand (``sims.arm_hand``), with its Meshcat replay.

A stage that raises is reported with its error in the report and makes the exit status non-zero.
All parameters come from :class:`DemoConfig` (embedded defaults = ``sims/configs/demo.yaml``);
``--config FILE.yaml`` overrides any subset of them.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from robust_dexterity.models.hand import set_hand_state
from robust_dexterity.sims.arm_hand.study import ArmHandParams, run_arm_hand
from robust_dexterity.sims.common import output_dir, save_replay, write_json
from robust_dexterity.sims.config import load_typed
from robust_dexterity.sims.hand.figures import run_figures
from robust_dexterity.sims.hand.gains import load_or_synthesize
from robust_dexterity.sims.hand.scene import (
    build_hand_scene,
    grasp_path,
    hand_info,
    write_grasp_figure,
)
from robust_dexterity.sims.kernels.study import (
    double_pendulum_report,
    gilbert_tan_report,
    pendulum_report,
)
from robust_dexterity.sims.report import Comparison, Section, Table, write_report
from robust_dexterity.sims.viability.arm import (
    ArmCartesianParams,
    ArmJointParams,
    run_arm_cartesian,
    run_arm_joint,
)
from robust_dexterity.sims.viability.joint import JointStudyParams, run_study
from robust_dexterity.synthesis.controllers import CONTROLLERS, SynthesisConfig
from robust_dexterity.synthesis.dregion import RegionInfeasibleError
from robust_dexterity.synthesis.scenario_bounds import sample_size, sample_size_optimality
from robust_dexterity.synthesis.viability import JointLimits, discrete_time_condition

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
DEFAULT_CONFIG_FILE = CONFIG_DIR / "demo.yaml"
STAGES = (
    "synthesis",
    "hand_model",
    "hand_closed_loop",
    "viability_joint",
    "viability_arm",
    "kernels",
    "arm_hand",
)


# ------------------------------------------------------------------------------------------------
# Configuration
# ------------------------------------------------------------------------------------------------


@dataclass
class HandModelParams:
    lipschitz_samples: int = 2000  # Xi samples for L_A, L_B (sims.hand_cli.hand_info)
    acceptance_samples: int = 20000
    seed: int = 0
    replay: bool = True  # the grasps (IC1 -> IC2) as a Meshcat replay


@dataclass
class KernelParams:
    lengths: list[float] = field(default_factory=lambda: [1.5, 2.0])  # m, printed and fitted
    methods: str = "all"  # exact | bravo | certified | all
    gilbert_tan: bool = True
    double_pendulum: bool = True


@dataclass
class ClosedLoopParams:
    duration: float = 6.0  # s, the paper's Figs. 2-3
    controllers: list[str] = field(default_factory=lambda: ["delta", "feas", "opt"])


@dataclass
class DemoConfig:
    """Every parameter of ``rdex demo``; the defaults are the sources' settings."""

    stages: list[str] = field(default_factory=lambda: list(STAGES))
    single_joint: JointStudyParams = field(default_factory=JointStudyParams)
    arm_joint: ArmJointParams = field(default_factory=ArmJointParams)
    arm_cartesian: ArmCartesianParams = field(default_factory=ArmCartesianParams)
    hand_model: HandModelParams = field(default_factory=HandModelParams)
    kernels: KernelParams = field(default_factory=KernelParams)
    arm_hand: ArmHandParams = field(default_factory=ArmHandParams)
    closed_loop: ClosedLoopParams = field(default_factory=ClosedLoopParams)
    # The arm-hand runs with the arm still (the fixed-base baseline), next to the moving ones.
    arm_hand_baseline: bool = True
    # Scenarios of C^Xi_feas and C^Xi_opt; None: the N that Theorems 1 and 2 ask for. A smaller
    # N is a truncated run, recorded as such in the gain files.
    synthesis_samples: int | None = None
    # Replays of the Baxter viability runs (three methods x two tests, ~40 MB each): off by default.
    viability_replays: bool = False

    def __post_init__(self) -> None:
        unknown = [s for s in self.stages if s not in STAGES]
        if unknown:
            raise ValueError(f"stages {unknown} are unknown; valid: {', '.join(STAGES)}")


def quick_config(config: DemoConfig) -> DemoConfig:
    """Shorter simulations and smaller samples (``--quick``, for tests): same stages."""
    c = dataclasses.replace(config)
    c.single_joint = dataclasses.replace(config.single_joint, steps=20)
    c.arm_joint = dataclasses.replace(config.arm_joint, duration=0.3)
    c.arm_cartesian = dataclasses.replace(config.arm_cartesian, duration=0.2)
    c.hand_model = dataclasses.replace(
        config.hand_model, lipschitz_samples=100, acceptance_samples=1000
    )
    c.kernels = dataclasses.replace(
        config.kernels, lengths=[1.5], methods="certified", gilbert_tan=False, double_pendulum=False
    )
    c.arm_hand = dataclasses.replace(config.arm_hand, duration=0.4)
    c.closed_loop = dataclasses.replace(config.closed_loop, duration=1.0, controllers=["nominal"])
    c.synthesis_samples = 200
    c.arm_hand_baseline = False
    return c


def load_config(path: Path | None) -> DemoConfig:

    if path is None:
        return DemoConfig()
    return load_typed(Path(path), DemoConfig)


# ------------------------------------------------------------------------------------------------
# Stages
# ------------------------------------------------------------------------------------------------


@dataclass
class StageContext:
    out: Path
    config: DemoConfig
    quick: bool
    meshcat: object  # Meshcat used to record replays (always), live when --meshcat


def _fmt(value, digits: int = 4) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if value == 0.0:
            return "0"
        if not math.isfinite(value):
            return str(value)
        return f"{value:.{digits}g}"
    return str(value)


def _violation_table(title: str, rows: dict) -> Table:
    return Table(
        ["method", "max position violation [rad]", "max velocity violation [rad/s]", "steps"],
        [
            [
                method,
                _fmt(row["max_position_violation"], 3),
                _fmt(row["max_velocity_violation"], 3),
                f"{row['steps_in_violation']} / {row['steps']}",
            ]
            for method, row in rows.items()
        ],
        title,
    )


def _violation_row_sets(tables, prefix: str = ""):
    """(title, {method: row}) for every level of ``tables`` whose values are violation rows (the
    studies nest them by plant and/or disturbance)."""
    if not isinstance(tables, dict) or not tables:
        return
    if all(isinstance(v, dict) and "max_position_violation" in v for v in tables.values()):
        yield prefix or "all", tables
        return
    for key, value in tables.items():
        yield from _violation_row_sets(value, f"{prefix}, {key}" if prefix else str(key))


def stage_synthesis(ctx: StageContext) -> Section:

    # Gains are cached as <out>/gains/<name>.json and reused while their spec hash matches.
    rows, summary = [], {}
    config = SynthesisConfig(samples=ctx.config.synthesis_samples)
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
                _fmt(meta.get("N")),
                _fmt(meta.get("N_required")),
                _fmt(meta.get("support_count")),
                _fmt(meta.get("epsilon_a_priori")),
                _fmt(meta.get("epsilon_a_posteriori")),
                _fmt(meta.get("gamma")),
                _fmt(meta.get("solver")),
                "cached"  # a reused gain file: no synthesis ran in this run
                if meta.get("cache", {}).get("status") == "reused"
                else _fmt(meta.get("time_synthesis_s"), 3),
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
            _fmt(n),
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
            _fmt(n_opt),
            "111714",
            "no reading of Theorem 2 reproduces the paper's number exactly; this is the "
            "nearest (L = L_xi2, beta = 0.99). C^Xi_opt above uses the full N, not the "
            "paper's truncated 16607",
        )
    )
    return comparisons


def stage_hand_model(ctx: StageContext) -> Section:

    p = ctx.config.hand_model
    folder = output_dir(ctx.out, "hand")
    info = hand_info(
        lipschitz_samples=p.lipschitz_samples, acceptance_samples=p.acceptance_samples, seed=p.seed
    )
    write_json(folder / "hand_info.json", info)
    section = Section(
        "Planar two-finger hand: model, grasp map, object-level linearization (paper Sec. II)",
        "Geometry solved so that IC1 and IC2 are grasps of the same hand with the same contact "
        "points (models/README.md). Lipschitz constants of xi -> A, B over Xi by sampled Jacobian "
        f"norms ({info['lipschitz']['paper']['samples']} samples, safety factor "
        f"{info['lipschitz']['paper']['safety_factor']}), in the paper's units.",
    )
    paper = list(info["paper_L_xi"])
    ours = list(info["lemma1_paper_units_mu1_theta30"]["L_1_L_2_L_3"])
    for i, (mine, theirs) in enumerate(zip(ours, paper, strict=True)):
        section.comparisons.append(
            Comparison(
                f"Lemma 1 constant L_{i + 1} (mu = 1, theta = 30 deg, paper units) vs L_xi{i + 1}",
                _fmt(float(mine)),
                _fmt(float(theirs)),
                "cannot match: the paper gives neither its inertias, its mu nor the norm on xi; "
                "its three values also contradict its own Lemma 1, which fixes "
                "L_1 : L_2 : L_3 = 2 : 1 : 2.73 at theta = 30 deg (docs/hand.md)",
            )
        )
    lip = info["lipschitz"]["paper"]
    section.tables.append(
        Table(
            ["L_A", "L_A of A_tilde", "L_B", "samples"],
            [[_fmt(lip["L_A"]), _fmt(lip["L_A_tilde"]), _fmt(lip["L_B"]), _fmt(lip["samples"])]],
            "sampled Lipschitz constants of xi -> A, B over Xi (paper units)",
        )
    )
    sets = info["sets"]
    section.tables.append(
        Table(
            ["quantity", "value"],
            [
                [
                    "Xi acceptance rate (poses whose q lies in the paper's box)",
                    _fmt(sets["xi_acceptance_rate"]),
                ],
                ["Delta grid points (C^Delta)", _fmt(sets["delta_grid_points"])],
                [
                    "eigenvalues of A at the equilibrium",
                    ", ".join(
                        f"{re:.4g}{im:+.4g}j"
                        for re, im in info["at_equilibrium"]["eig_A_real_imag"]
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


def stage_hand_closed_loop(ctx: StageContext) -> Section:
    # It reads the gains the synthesis stage cached under <out>/gains and writes <out>/hand.
    p = ctx.config.closed_loop
    result = run_figures(
        ctx.out, duration=p.duration, controllers=tuple(p.controllers), progress=False
    )
    folder = output_dir(ctx.out, "hand")
    write_json(folder / "demo_hand_closed_loop.json", result)
    section = Section(
        "Closed-loop in-hand manipulation (paper Sec. IV-D, Figs. 2-6)",
        "The paper reports that at IC2 C^Delta loses stability, C^Xi_opt tracks best, and the "
        "contact forces stay in the friction cones. Our simulation's numbers follow.",
    )
    metrics = result.get("metrics", {})
    rows, ic2 = [], {}
    for name, by_ic in metrics.items():
        for ic in ("ic1", "ic2"):
            entry = by_ic.get(ic)
            if not isinstance(entry, dict):
                continue
            rows.append([name, ic, *(_fmt(entry.get(k)) for k in _CLOSED_LOOP_KEYS)])
            if ic == "ic2":
                ic2[name] = entry
    if rows:
        section.tables.append(Table(["controller", "initial condition", *_CLOSED_LOOP_KEYS], rows))
    if "delta" in ic2:
        e = ic2["delta"]
        section.comparisons.append(
            Comparison(
                "C^Delta at IC2",
                f"grasp kept: {_fmt(e.get('grasp_kept'))}, "
                f"RMS {_fmt(e.get('rms_position_error_mm'))} mm",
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
        if isinstance(e, dict) and isinstance(e.get("max_cone_ratio"), float)
    ]
    if ratios:
        section.comparisons.append(
            Comparison(
                "largest |f_t| / (mu f_n) over all runs (<= 1: inside the cones)",
                _fmt(max(ratios)),
                "inside the cones",
                "" if max(ratios) <= 1.0 else "some contact slid: see the cone figures",
            )
        )
    if result.get("skipped_controllers"):
        section.text += "\n\nControllers without gains (synthesis failed): " + "; ".join(
            f"{k}: {v}" for k, v in result["skipped_controllers"].items()
        )
    section.figures += [Path(f) for f in result.get("figures", {}).values()]
    section.links += [(f"replay {p.stem}", p) for p in sorted(folder.glob("closed_loop*.html"))]
    return section


def stage_viability_joint(ctx: StageContext) -> Section:

    folder = output_dir(ctx.out, "viability_joint")
    result = run_study(ctx.config.single_joint, out_dir=folder, progress=False)
    write_json(folder / "single_joint.json", result)
    section = Section(
        "Robust viability: single joint (thesis Sec. 2.4.1, Figs. 2.1, 2.4-2.11)",
        "One joint (q in [-2, 2] rad, v_max 5 rad/s, a_max 10 rad/s^2, dt 0.1 s) always asks for "
        "the largest admissible acceleration toward q_max while a disturbance w_max = a_max / 3 "
        "is added. The thesis shows the naive and the (non-robust) viability bounds violating the "
        "limits under disturbance and the robust bounds keeping them.",
    )
    robust_steps = {}
    for title, rows in _violation_row_sets(result["tables"]):
        section.tables.append(_violation_table(title, rows))
        if "robust" in rows:
            robust_steps[title] = rows["robust"]["steps_in_violation"]
    for title, steps in robust_steps.items():
        in_thesis = "multibody" not in title
        section.comparisons.append(
            Comparison(
                f"robust bounds, {title}: steps in violation",
                str(steps),
                "0 (Figs. 2.6-2.11)" if in_thesis else "- (the thesis has the ideal joint only)",
                "" if steps == 0 else "see docs/viability.md",
            )
        )
    condition = discrete_time_condition(JointLimits(-0.1, 0.1, 10.0, 10.0), 0.1)
    alpha_1 = float(np.ravel(condition.alpha_1)[0])
    alpha_2 = float(np.ravel(condition.alpha_2)[0])
    section.comparisons += [
        Comparison("alpha_1 of example (2.29)", _fmt(alpha_1, 3), "0.382"),
        Comparison("alpha_2 of example (2.29)", _fmt(alpha_2, 4), "2.618"),
    ]
    section.figures += [Path(f) for f in result.get("figures", [])]
    section.links += [(f"replay {Path(r).stem}", Path(r)) for r in result.get("replays", [])]
    return section


def stage_viability_arm(ctx: StageContext) -> Section:

    folder = output_dir(ctx.out, "viability_arm")
    meshcat = ctx.meshcat if ctx.config.viability_replays else None
    results = {
        "arm_joint": run_arm_joint(
            ctx.config.arm_joint, out_dir=folder, meshcat=meshcat, progress=False
        ),
        "arm_cartesian": run_arm_cartesian(
            ctx.config.arm_cartesian, out_dir=folder, meshcat=meshcat, progress=False
        ),
    }
    section = Section(
        "Robust viability: Baxter in joint and Cartesian space (thesis Sec. 2.4.2)",
        "Each test on the thesis' ideal acceleration-level plant (where the robust filter must "
        "show zero violations) and on the full Baxter MultibodyPlant driven by inverse-dynamics "
        "torques held over the control period, with the velocity-sign disturbance "
        "(docs/baxter.md).",
    )
    for name, result in results.items():
        write_json(folder / f"{name}.json", result)
        for plant, entry in result["plants"].items():
            section.tables.append(_violation_table(f"{name}, {plant} plant", entry["table"]))
            for method, gap in entry.get("acceleration_gap", {}).items():
                if method != "robust":
                    continue
                section.text += (
                    f"\n\n{name}, multibody plant, robust: the real acceleration differs from "
                    f"a + w by up to {gap['max_per_step']:.3g} rad/s^2 per step "
                    f"({gap['max_per_step_joint']}); an admissible w_max covers it: "
                    f"{'yes' if gap['covered_by_admissible_w_max'] else 'no'}."
                )
            for label, replay in entry.get("replays", {}).items():
                section.links.append((f"replay {name} {label}", Path(replay)))
        real = result["plants"].get("multibody", {}).get("table", {}).get("robust")
        if real is not None:
            section.comparisons.append(
                Comparison(
                    f"{name}, Baxter MultibodyPlant, robust: max position violation [rad]",
                    _fmt(real["max_position_violation"], 3),
                    "- (the thesis simulates the ideal plant only)",
                    ""
                    if real["steps_in_violation"] == 0
                    else "the real plant's acceleration differs from a + w (torque held over the "
                    "period, M and the bias change within it): that gap is a disturbance the "
                    "filter was not told about (docs/baxter.md)",
                )
            )
        ideal = result["plants"].get("ideal", {}).get("table", {}).get("robust")
        if ideal is not None:
            section.comparisons.append(
                Comparison(
                    f"{name}, ideal plant, robust: steps in violation",
                    str(ideal["steps_in_violation"]),
                    "0 (Figs. 2.18-2.23, 2.26-2.32)",
                    "" if ideal["steps_in_violation"] == 0 else "see docs/baxter.md",
                )
            )
        section.figures += [Path(f) for f in result.get("figures", [])]
        if result.get("w_max_capped_joints"):
            section.text += (
                f"\n\n{name}: w_max capped to the admissible ratio of (2.28) on "
                f"{', '.join(result['w_max_capped_joints'])} (the thesis states the conditions "
                "verified; at this dt they are not for these joints)."
            )
    return section


def stage_kernels(ctx: StageContext) -> Section:
    p = ctx.config.kernels
    folder = output_dir(ctx.out, "kernels")
    results = {
        f"pendulum_l{length:g}": pendulum_report(length, p.methods, None, folder)
        for length in p.lengths
    }
    if p.gilbert_tan:
        results["gilbert_tan"] = gilbert_tan_report(folder)
    if p.double_pendulum:
        results["double_pendulum"] = double_pendulum_report(folder)
    write_json(folder / "kernels.json", results)
    section = Section(
        "Viability kernels under torque limits (thesis chapter 3)",
        "The torque-limited pendulum of Sec. 3.3.3-3.4 (m = 1.5 kg, |tau| <= 15 N m, q in "
        "[0, 0.5] rad, v in [0, 2] rad/s), at the printed length l = 1.5 m and at l = 2.0 m, the "
        "length that reproduces the thesis' 'ground truth' 1.92 rad/s (docs/kernels.md).",
    )
    rows = []
    for name, report in results.items():
        if not name.startswith("pendulum"):
            continue
        length = report["length_m"]
        exact = report["exact"]["v_max_viable_at_q0"]
        section.comparisons.append(
            Comparison(
                f"largest viable velocity at q = 0, exact, l = {length:g} m",
                _fmt(exact),
                "1.92 rad/s",
                (
                    "at the printed l = 1.5 m the exact kernel reaches the velocity bound 2.0; the "
                    "thesis' 1.92 corresponds to l = 2.0 m (exact 1.9238)"
                    if abs(length - 1.5) < 1e-9
                    else "the thesis' brute-force value is 1.92; the exact boundary (backward "
                    "integration, checked against the energy closed form) gives this"
                ),
            )
        )
        for run in report.get("bravo", []):
            fraction = run["threshold_fraction"]
            if run.get("thesis_boxes") is not None:
                section.comparisons.append(
                    Comparison(
                        f"extended Bravo box count, threshold 1/{round(1 / fraction)}, l = {length:g} m",
                        str(run["boxes"]),
                        str(run["thesis_boxes"]),
                        "the thesis' list management (Alg. 8 discards a kept box with its areas, "
                        "Alg. 9 re-analyzes whole strips) is not recoverable from the text and "
                        "ours refines more, so we keep more, more accurate boxes (docs/kernels.md)"
                        if run["boxes"] != run["thesis_boxes"]
                        else "",
                    )
                )
            if run.get("thesis_v_at_q0") is not None:
                section.comparisons.append(
                    Comparison(
                        f"extended Bravo v at q = 0, threshold 1/{round(1 / fraction)}, l = {length:g} m",
                        _fmt(run["v_at_q0_approx"]),
                        _fmt(run["thesis_v_at_q0"]),
                        "the thesis' value is for its (l = 2 m) pendulum and its own box lists; "
                        "at l = 1.5 m the exact kernel reaches the bound 2.0 at q = 0, and the "
                        "literal Alg. 8 can discard the top-left strip (docs/kernels.md)"
                        if abs(length - 1.5) < 1e-9
                        else "more boxes refine closer to the exact kernel (1.9238 rad/s); the "
                        "thesis' list management is not recoverable from the text",
                    )
                )
            rows.append(
                [
                    f"l = {length:g}, Bravo 1/{round(1 / fraction)}",
                    str(run["boxes"]),
                    _fmt(run["v_at_q0_approx"]),
                    _fmt(run["gap_at_q0_percent"], 3),
                    _fmt(run["seconds"], 3),
                ]
            )
            if run.get("figure"):
                section.figures.append(Path(run["figure"]))
        certified = report.get("certified")
        if certified:
            rows.append(
                [
                    f"l = {length:g}, certified ({certified['cells']} cells)",
                    str(certified["boxes"]),
                    _fmt(certified["v_at_q0_approx"]),
                    _fmt(certified["worst_gap_percent"], 3),
                    _fmt(certified["seconds"], 3),
                ]
            )
            if certified.get("figure"):
                section.figures.append(Path(certified["figure"]))
    section.tables.append(
        Table(
            ["method", "boxes", "v at q = 0 [rad/s]", "gap [%]", "time [s]"],
            rows,
            "inner approximations against the exact kernel (target of the certified set: "
            "<= 0.1 % worst gap in <= 10 ms)",
        )
    )
    for name in ("gilbert_tan", "double_pendulum"):
        if name in results:
            report = results[name]
            flat = {k: v for k, v in report.items() if isinstance(v, int | float | str | bool)}
            section.tables.append(
                Table(["quantity", "value"], [[k, _fmt(v)] for k, v in flat.items()], name)
            )
            section.figures += [
                Path(v)
                for k, v in report.items()
                if k.endswith("figure") and isinstance(v, str | Path)
            ]
    already = set(section.figures)
    section.figures += [f for f in sorted(folder.glob("*.png")) if f not in already]
    return section


def stage_arm_hand(ctx: StageContext) -> Section:

    folder = output_dir(ctx.out, "arm_hand")
    meshcat = ctx.meshcat
    if meshcat is not None:
        meshcat.Delete()
    result = run_arm_hand(
        ctx.config.arm_hand,
        folder,
        meshcat,
        baseline=ctx.config.arm_hand_baseline,
        progress=False,
        gain_dir=ctx.out,
    )
    write_json(folder / "arm_hand.json", result)
    section = Section(
        "Beyond both sources: Baxter carrying the two-finger hand",
        "Baxter's left arm runs a closed wrist path under the task-space viability QP (2.56) "
        "with the robust bounds and a velocity-sign disturbance; the hand, welded to the left "
        "gripper with its plane level, moves the object by the paper's 40 mm / 11 degrees. Hand "
        "controllers: 'scenario' is the paper's object-level state feedback (eqs. 3, 15; "
        "systems/object_controller.py) plus what the moving wrist adds to the hand's dynamics "
        "(systems/mounted_hand.py: gravity in the turning plane and the arm's acceleration a + w, "
        "on the fingers directly and on the object as a wrench its internal-force QP raises the "
        "squeeze against), 'stand_in' an object-level PID through the same torque map "
        "(50 rad/s). Each runs with the arm moving and with the arm still; the difference is "
        "what the object-level model's fixed-base assumption costs (docs/demo.md).",
    )
    if "scenario_gain" in result:
        section.text += f"\n\nScenario controller gain: {result['scenario_gain']}."
    rows = []
    for name, entry in result["runs"].items():
        a, h, palm = entry["arm"], entry["hand"], entry["palm"]
        rows.append(
            [
                name,
                "completed" if entry["completed"] else f"stopped: {entry['failure']}",
                _fmt(a["max_position_violation"], 3),
                _fmt(a["max_velocity_violation"], 3),
                _fmt(h["rms_position_error_mm"], 3),
                _fmt(h["rms_rotation_error_deg"], 3),
                _fmt(h["max_cone_ratio"], 3),
                _fmt(h["grasp_kept"]),
                _fmt(h["rotation_tracked"]),
                _fmt(palm["max_in_plane_acceleration"], 3),
            ]
        )
    section.tables.append(
        Table(
            [
                "run",
                "status",
                "arm max pos. viol. [rad]",
                "arm max vel. viol. [rad/s]",
                "object RMS error [mm]",
                "object RMS error [deg]",
                "max |f_t| / (mu f_n)",
                "grasp kept",
                "rotation tracked",
                "palm in-plane accel. [m/s^2]",
            ],
            rows,
        )
    )
    for controller, cost in result.get("fixed_base_cost", {}).items():
        section.text += (
            f"\n\n{controller}: the moving base costs "
            f"{cost['rms_position_error_increase_mm']:+.2f} mm and "
            f"{cost['rms_rotation_error_increase_deg']:+.2f} deg of RMS tracking error and "
            f"{cost['max_cone_ratio_increase']:+.2f} of friction-cone usage against the "
            "arm-still run."
        )
    section.figures += [Path(f) for f in result["figures"]]
    if result.get("replay"):
        section.links.append(("Meshcat replay: Baxter carrying the hand", Path(result["replay"])))
    return section


STAGE_FUNCTIONS: dict[str, Callable[[StageContext], Section]] = {
    "synthesis": stage_synthesis,
    "hand_model": stage_hand_model,
    "hand_closed_loop": stage_hand_closed_loop,
    "viability_joint": stage_viability_joint,
    "viability_arm": stage_viability_arm,
    "kernels": stage_kernels,
    "arm_hand": stage_arm_hand,
}


# ------------------------------------------------------------------------------------------------
# Orchestration
# ------------------------------------------------------------------------------------------------


@dataclass
class StageOutcome:
    name: str
    status: str  # "ok" | "not available" | "failed"
    seconds: float
    message: str = ""


@dataclass
class DemoResult:
    report: Path
    outcomes: list[StageOutcome]
    seconds: float

    @property
    def failed(self) -> list[str]:
        return [o.name for o in self.outcomes if o.status == "failed"]

    @property
    def exit_status(self) -> int:
        return 1 if self.failed else 0


def run_demo(
    out: Path,
    config: DemoConfig | None = None,
    *,
    quick: bool = False,
    meshcat=None,
    progress: bool = True,
) -> DemoResult:
    """Runs every configured stage, writes ``out/report.html`` and ``out/demo.json``."""
    from tqdm import tqdm

    config = config or DemoConfig()
    if quick:
        config = quick_config(config)
    out = output_dir(out)
    ctx = StageContext(out=out, config=config, quick=quick, meshcat=meshcat)
    sections: list[Section] = []
    outcomes: list[StageOutcome] = []
    start = time.perf_counter()
    bar = tqdm(config.stages, desc="rdex demo", file=sys.stderr, disable=not progress)
    for name in bar:
        bar.set_postfix_str(name)
        t0 = time.perf_counter()
        try:
            section = STAGE_FUNCTIONS[name](ctx)
            outcome = StageOutcome(name, "ok", time.perf_counter() - t0)
        except Exception as err:  # a failing stage is reported, and fails the exit status
            outcome = StageOutcome(
                name, "failed", time.perf_counter() - t0, f"{type(err).__name__}: {err}"
            )
            section = Section(
                f"{name}: FAILED",
                f"The stage raised {type(err).__name__}: {err}\n\n"
                + traceback.format_exc(limit=-3).replace(f"{Path.cwd()}/", "")[-3000:],
            )
            print(f"rdex demo: stage {name} failed: {err}", file=sys.stderr)
        section.text = (section.text + f"\n\nstage time: {outcome.seconds:.1f} s").strip()
        sections.append(section)
        outcomes.append(outcome)
    total = time.perf_counter() - start
    summary = Section(
        "Stages",
        tables=[
            Table(
                ["stage", "status", "time [s]", "note"],
                [[o.name, o.status, f"{o.seconds:.1f}", o.message] for o in outcomes],
                f"total {total:.0f} s{' (--quick: shortened simulations)' if quick else ''}",
            )
        ],
    )
    report = write_report(
        out / "report.html",
        "robust-dexterity: scenario-LMI in-hand manipulation and robust viability",
        [summary, *sections],
        intro=(
            "Every figure of every stage, with our numbers beside the sources' (the scenario-LMI "
            "in-hand manipulation paper and the robust viability thesis) and a sentence for each "
            "discrepancy. Replays are self-contained Meshcat HTML files (no network needed)."
        ),
    )
    write_json(
        out / "demo.json",
        {
            "quick": quick,
            "seconds": total,
            "stages": [dataclasses.asdict(o) for o in outcomes],
            "report": report,
        },
    )
    return DemoResult(report, outcomes, total)
