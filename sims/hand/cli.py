"""``rdex hand info | show | sim | figures | montecarlo``: the two-finger hand of the scenario-LMI
paper (Sec. II and IV) and its closed loop.

Each subcommand is a :class:`~robust_dexterity.sims.command.Command` of ``COMMANDS``; its schema
is in ``params.py``."""

from __future__ import annotations

import math
import sys

import numpy as np
from robust_dexterity.models.hand import Q_EQ, XO_EQ, set_hand_state
from robust_dexterity.sims.command import Command, add_campaign_flags, add_flag, run_study_command
from robust_dexterity.sims.common import print_json
from robust_dexterity.sims.hand.closed_loop import ClosedLoopConfig, run_closed_loop
from robust_dexterity.sims.hand.faults import FAULTS_COMMAND
from robust_dexterity.sims.hand.figures import (
    montecarlo_figure,
    run_figures,
    stroboscopic_figure,
    tracking_figure,
)
from robust_dexterity.sims.hand.gains import GAIN_SOURCES, controller_gain, controller_params
from robust_dexterity.sims.hand.montecarlo import MonteCarloInterrupted, run_from_params
from robust_dexterity.sims.hand.params import (
    HandFiguresParams,
    HandInfoParams,
    HandShowParams,
    HandSimParams,
    MonteCarloParams,
)
from robust_dexterity.sims.hand.results import HandInfo, MonteCarloResult
from robust_dexterity.sims.hand.scene import (
    build_hand_scene,
    grasp_path,
    hand_info,
    write_grasp_figure,
)
from robust_dexterity.sims.parallel import interrupt_once
from robust_dexterity.synthesis.hand_dynamics import DESIGN_MODELS

CONTROLLER_CHOICES = GAIN_SOURCES  # delta feas opt nominal feas_max_decay


def _sim_study(params: HandSimParams, ctx) -> dict:
    # Bad input was rejected at load (HandSimParams, delta in mm); the gain may be synthesized.
    config = ClosedLoopConfig(ic=params.ic, delta=params.delta * 1e-3, duration=params.duration)
    gain, info = controller_gain(params.controller, ctx.root, params.synthesis.synthesis())
    result = run_closed_loop(config, controller_params(gain), ctx.meshcat)
    stem = _sim_stem(params)
    payload = {
        "controller": info,
        "gain": np.asarray(gain),
        "metrics": result.metrics,
        "figures": {
            "tracking": tracking_figure(
                {params.controller: result},
                ctx.out / f"{stem}_tracking.png",
                f"IC{params.ic}, {stem}",
            ),
            "strobe": stroboscopic_figure(result, ctx.out / f"{stem}_strobe.png", stem),
        },
    }
    if ctx.meshcat is not None:
        payload["meshcat_url"] = ctx.meshcat.web_url()
    return payload


def _sim_stem(params: HandSimParams) -> str:
    return f"sim_ic{params.ic}_{params.controller}_delta{params.delta:g}mm"


def _sim_text(params: HandSimParams):
    def text(payload: dict) -> str:
        m = payload["metrics"]
        return (
            f"IC{params.ic} {params.controller} delta={params.delta} mm: RMS error "
            f"{m['rms_position_error_mm']:.3f} mm / {m['rms_angle_error_deg']:.3f} deg, final "
            f"{m['final_position_error_mm']:.3f} mm / {m['final_angle_error_deg']:.3f} deg, "
            f"settling {m['settling_time_after_move_s']:.2f} s after the move, max cone ratio "
            f"{m['max_cone_ratio']:.3f}, slip {m['slip_mm']} mm, grasp kept {m['grasp_kept']}, "
            f"real-time factor {m['real_time_factor']:.2f}"
        )

    return text


def run_sim(args) -> int:
    return run_study_command(
        args,
        _sim_study,
        folder="hand",
        json_name=lambda p, payload: f"{_sim_stem(p)}.json",
        file_key="metrics_file",
        replay=lambda p, payload: f"{_sim_stem(p)}.html",
        text=_sim_text(args.params),
    )


def run_figures_command(args) -> int:
    p: HandFiguresParams = args.params
    # run_figures writes <out>/hand and reads the gain cache <out>/gains.
    summary = run_figures(
        args.out,
        duration=p.duration,
        controllers=tuple(p.controllers),
        synthesis=p.synthesis.synthesis(),
        progress=not args.no_progress,
        workers=p.workers,
    )
    if args.json:
        print_json(summary)
    else:
        for name, path in summary.figures.items():
            print(f"{name}: {path}")
        for name, why in summary.skipped_controllers.items():
            print(f"skipped {name}: {why}", file=sys.stderr)
    return 0


def _montecarlo_study(params: MonteCarloParams, ctx) -> MonteCarloResult:
    with interrupt_once():  # a second Ctrl-C cannot interrupt the clean-up
        result = run_from_params(params, ctx.root)
    result.figure = str(montecarlo_figure(result, ctx.out / "montecarlo.png"))
    return result


def _montecarlo_text(report: MonteCarloResult) -> str:
    lines = []
    for name, s in report.summary.items():
        rms = s.rms_position_error_mm
        median, p95 = (math.nan, math.nan) if rms is None else (rms.median, rms.p95)
        low, high = s.success_ci99
        lines.append(
            f"{name}: success {s.success_rate:.0%} of {s.runs} runs (99 % CI "
            f"{low:.0%}-{high:.0%}), grasp kept {s.grasp_kept_rate:.0%}, RMS error median "
            f"{median:.2f} mm, 95th pct {p95:.2f} mm"
        )
    verdict = report.ic2_statement
    lines.append(f"'C^Delta loses stability at IC2': {verdict.verdict} ({vars(verdict)})")
    return "\n".join(lines)


def run_montecarlo_command(args) -> int:
    try:
        return _run_montecarlo(args)
    except MonteCarloInterrupted as stop:
        # Nothing is written: montecarlo.json stays as it was (a complete earlier campaign).
        print(
            f"rdex hand montecarlo: interrupted: {stop.done} of {stop.total} runs done, "
            "pending runs cancelled, nothing written",
            file=sys.stderr,
        )
        return 130


def _run_montecarlo(args) -> int:
    return run_study_command(
        args,
        _montecarlo_study,
        folder="hand",
        json_name="montecarlo.json",
        text=_montecarlo_text,
    )


def _add_synthesis_flags(parser) -> None:
    add_flag(
        parser,
        "--r",
        "synthesis.r",
        type=float,
        help="D-region disk radius of the synthesis (paper: 7)",
    )
    add_flag(
        parser,
        "--mu",
        "synthesis.mu",
        type=float,
        help="normalisation bound mu of the synthesis (1)",
    )
    add_flag(
        parser,
        "--alpha",
        "synthesis.alpha",
        type=float,
        help="D-region decay rate of the synthesis (paper: 0.5)",
    )
    add_flag(
        parser,
        "--design-model",
        "synthesis.design_model",
        choices=DESIGN_MODELS,
        help="model the gains are designed on: implemented (law (3), default) or paper",
    )


def _register_sim(parser) -> None:
    _add_synthesis_flags(parser)
    add_flag(parser, "--ic", "ic", type=int, choices=(1, 2), help="initial condition (1)")
    add_flag(
        parser,
        "--controller",
        "controller",
        choices=CONTROLLER_CHOICES,
        help="gain (feas: C^Xi_feas; opt is infeasible at the paper's region, docs/synthesis.md)",
    )
    add_flag(
        parser, "--delta", "delta", type=float, help="true contact-2 offset in mm, in [-4, 5] (0)"
    )
    add_flag(parser, "--duration", "duration", type=float, help="seconds (6)")


def _register_figures(parser) -> None:
    _add_synthesis_flags(parser)
    add_flag(parser, "--duration", "duration", type=float, help="seconds (6)")
    add_flag(
        parser,
        "--controllers",
        "controllers",
        nargs="+",
        choices=CONTROLLER_CHOICES,
        help="controllers to draw (delta feas opt nominal)",
    )
    add_flag(parser, "--workers", "workers", type=int, help="processes (default: one per core)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _register_montecarlo(parser) -> None:
    _add_synthesis_flags(parser)
    add_flag(parser, "--runs", "runs", type=int, help="draws of (delta, x_o0) (20)")
    add_campaign_flags(parser)
    add_flag(parser, "--duration", "duration", type=float, help="seconds (4)")
    add_flag(
        parser,
        "--controllers",
        "controllers",
        nargs="+",
        choices=CONTROLLER_CHOICES,
        help="controllers to compare (delta feas; opt is infeasible at the paper's region)",
    )


def _format_info(info: HandInfo) -> str:
    def mat(m, scale=1.0):
        return np.array2string(np.asarray(m) * scale, precision=4, suppress_small=True)

    g = info.geometry
    at = info.at_equilibrium
    sets = info.sets
    lines = [
        "Planar two-finger hand (SI units; lengths in mm where noted)",
        f"  finger 1 base {np.round(np.array(g.finger1_base) * 1e3, 3)} mm, links "
        f"{np.round(np.array(g.finger1_links) * 1e3, 3)} mm (mirrored)",
        f"  finger 2 base {np.round(np.array(g.finger2_base) * 1e3, 3)} mm, links "
        f"{np.round(np.array(g.finger2_links) * 1e3, 3)} mm",
        f"  fingertip radius {g.fingertip_radius * 1e3} mm, object 2 r0 = {2 * g.r0 * 1e3} mm, "
        f"gravity in plane {g.gravity_in_plane} m/s^2",
        "G(0) (eq. 30):",
        mat(info.grasp_map_G0),
        "J_h at q_eq:",
        mat(at.J_h),
        "object-level M at the equilibrium:",
        mat(at.M_object_level),
        f"tau_eq = {np.round(at.tau_eq, 5)} N m (squeeze {at.squeeze_normal_force_N} N)",
        "A_* at the equilibrium:",
        mat(at.A),
        "B_* at the equilibrium:",
        mat(at.B),
        f"eig(A_*) = {np.round(np.array(at.eig_A_real_imag) @ [1, 1j], 3)}",
        f"Delta = {sets.Delta_m} m, grid {sets.delta_grid_points} points; "
        f"object y in {sets.object_y_m} m",
        f"Xi acceptance rate {sets.xi_acceptance_rate:.4f} ({sets.xi_acceptance_samples} samples)",
    ]
    for units, est in info.lipschitz.items():
        lines.append(
            f"Lipschitz ({units} units, {est.samples} samples x {est.safety_factor}): "
            f"L_A = {est.L_A:.5g}, L_A~ = {est.L_A_tilde:.5g}, L_B = {est.L_B:.5g}"
        )
    lemma = info.lemma1_paper_units_mu1_theta30
    lines.append(
        f"Lemma 1 (paper units, mu = 1, theta = 30 deg): L = {lemma.L:.5g}; "
        f"(L_1, L_2, L_3) = {np.round(lemma.L_1_L_2_L_3, 2)}; "
        f"paper L_xi = {info.paper_L_xi}"
    )
    return "\n".join(lines)


def _info_study(params: HandInfoParams, ctx) -> HandInfo:
    return hand_info(
        lipschitz_samples=params.lipschitz_samples,
        acceptance_samples=params.acceptance_samples,
        seed=params.seed,
    )


def run_info(args) -> int:
    def text(info: dict) -> str:
        return _format_info(info)

    return run_study_command(args, _info_study, folder="hand", json_name="info.json", text=text)


def _show_study(params: HandShowParams, ctx) -> dict:
    result = {"figure": write_grasp_figure(ctx.out / "hand_grasps.png")}
    meshcat = ctx.meshcat
    if meshcat is not None:
        # The hand is ~0.2 m across: look down on its plane from close by.
        meshcat.SetCameraPose([-0.02, -0.07, 0.17], [-0.02, 0.01, 0.0])
        diagram, plant, handles, visualizer = build_hand_scene(meshcat)
        context = diagram.CreateDefaultContext()
        plant_context = plant.GetMyMutableContextFromRoot(context)
        x_o, q = grasp_path()
        visualizer.StartRecording()
        for k, (pose, joints) in enumerate(zip(x_o, q, strict=True)):
            context.SetTime(k / 30.0)
            set_hand_state(plant, plant_context, handles, joints, pose)
            diagram.ForcedPublish(context)
        visualizer.StopRecording()
        visualizer.PublishRecording()
        # Leave the live view at the design equilibrium.
        set_hand_state(plant, plant_context, handles, Q_EQ, XO_EQ)
        diagram.ForcedPublish(context)
        result["meshcat_url"] = meshcat.web_url()
    return result


def run_show(args) -> int:
    return run_study_command(
        args,
        _show_study,
        folder="hand",
        replay="hand_show.html",
        text=lambda result: f"figure written to {result['figure']}",
    )


def _register_info(parser) -> None:
    add_flag(
        parser,
        "--lipschitz-samples",
        "lipschitz_samples",
        type=int,
        help="Xi samples for L_A, L_B (2000)",
    )
    add_flag(parser, "--seed", "seed", type=int, help="sampler seed (0)")


COMMANDS = {
    "info": Command(
        help="geometry, G, J_h, M, the linearization, sets and Lipschitz constants",
        schema=HandInfoParams,
        register=_register_info,
        run=run_info,
    ),
    "show": Command(
        help="the hand and object at IC1/IC2: figure, Meshcat view and replay HTML",
        schema=HandShowParams,
        register=lambda parser: None,
        run=run_show,
        meshcat="show in Meshcat and save a replay HTML",
    ),
    "sim": Command(
        help="closed-loop contact simulation of one controller (paper Sec. IV-D)",
        schema=HandSimParams,
        register=_register_sim,
        run=run_sim,
        meshcat="live view and replay HTML",
        uses_gains=True,
    ),
    "figures": Command(
        help="closed-loop figures: tracking, stroboscopic view, poles (Figs. 2-6)",
        schema=HandFiguresParams,
        register=_register_figures,
        run=run_figures_command,
        uses_gains=True,
    ),
    "montecarlo": Command(
        help="Monte Carlo over delta and initial grasps: success rates",
        schema=MonteCarloParams,
        register=_register_montecarlo,
        run=run_montecarlo_command,
        uses_gains=True,
    ),
    "faults": FAULTS_COMMAND,
}
