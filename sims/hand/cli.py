"""``rdex hand info | show | sim | figures | montecarlo``: the two-finger hand of the scenario-LMI
paper (Sec. II and IV) and its closed loop.

Subcommands live in SUBCOMMANDS (name -> (adder, help)); each adder builds its parser and sets
``args.run``."""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys

import numpy as np
from robust_dexterity.models.hand import Q_EQ, XO_EQ, set_hand_state
from robust_dexterity.sims.common import (
    add_meshcat_args,
    add_output_args,
    keep_meshcat_alive,
    output_dir,
    print_json,
    save_replay,
    start_meshcat,
    write_json,
)
from robust_dexterity.sims.hand.closed_loop import ClosedLoopConfig, run_closed_loop
from robust_dexterity.sims.hand.faults import add_faults_subcommand
from robust_dexterity.sims.hand.figures import run_figures, stroboscopic_figure, tracking_figure
from robust_dexterity.sims.hand.gains import controller_gain, controller_params
from robust_dexterity.sims.hand.montecarlo import MonteCarloInterrupted, run_monte_carlo
from robust_dexterity.sims.hand.scene import (
    build_hand_scene,
    grasp_path,
    hand_info,
    write_grasp_figure,
)
from robust_dexterity.sims.parallel import interrupt_once
from robust_dexterity.synthesis.controllers import SynthesisConfig
from robust_dexterity.synthesis.dregion import DRegion

CONTROLLER_CHOICES = ("delta", "feas", "opt", "nominal")


def run_sim(args) -> int:

    out = output_dir(args.out, "hand")
    # Bad input first, before any synthesis runs.
    config = ClosedLoopConfig(ic=args.ic, delta=args.delta * 1e-3, duration=args.duration)
    gain, info = controller_gain(args.controller, args.out, _synthesis(args))
    meshcat = start_meshcat() if args.meshcat else None
    result = run_closed_loop(config, controller_params(gain), meshcat)
    stem = f"sim_ic{args.ic}_{args.controller}_delta{args.delta:g}mm"
    payload = {
        "controller": info,
        "gain": np.asarray(gain),
        "metrics": result.metrics,
        "figures": {
            "tracking": tracking_figure(
                {args.controller: result}, out / f"{stem}_tracking.png", f"IC{args.ic}, {stem}"
            ),
            "strobe": stroboscopic_figure(result, out / f"{stem}_strobe.png", stem),
        },
    }
    if meshcat is not None:
        payload["replay"] = save_replay(meshcat, out / f"{stem}.html")
        payload["meshcat_url"] = meshcat.web_url()
    payload["metrics_file"] = write_json(out / f"{stem}.json", payload)
    if args.json:
        print_json(payload)
    else:
        m = result.metrics
        print(
            f"IC{args.ic} {args.controller} delta={args.delta} mm: RMS error "
            f"{m['rms_position_error_mm']:.3f} mm / {m['rms_angle_error_deg']:.3f} deg, final "
            f"{m['final_position_error_mm']:.3f} mm / {m['final_angle_error_deg']:.3f} deg, "
            f"settling {m['settling_time_after_move_s']:.2f} s after the move, max cone ratio "
            f"{m['max_cone_ratio']:.3f}, slip {m['slip_mm']} mm, grasp kept {m['grasp_kept']}, "
            f"real-time factor {m['real_time_factor']:.2f}"
        )
    if meshcat is not None:
        keep_meshcat_alive(meshcat, hold=not args.no_hold)
    return 0


def run_figures_command(args) -> int:

    summary = run_figures(
        args.out,
        duration=args.duration,
        controllers=tuple(args.controllers),
        synthesis=_synthesis(args),
    )
    if args.json:
        print_json(summary)
    else:
        for name, path in summary["figures"].items():
            print(f"{name}: {path}")
        for name, why in summary["skipped_controllers"].items():
            print(f"skipped {name}: {why}", file=sys.stderr)
    return 0


def run_montecarlo_command(args) -> int:

    synthesis = _synthesis(args)
    gains = {name: controller_gain(name, args.out, synthesis)[0] for name in args.controllers}
    try:
        with interrupt_once():
            report = run_monte_carlo(
                args.runs,
                gains,
                seed=args.seed,
                duration=args.duration,
                workers=args.workers,
                scheduler=args.scheduler,
            )
    except MonteCarloInterrupted as stop:
        # Nothing is written: montecarlo.json stays as it was (a complete earlier campaign).
        print(
            f"rdex hand montecarlo: interrupted: {stop.done} of {stop.total} runs done, "
            "pending runs cancelled, nothing written",
            file=sys.stderr,
        )
        return 130
    path = write_json(output_dir(args.out, "hand") / "montecarlo.json", report)
    if args.json:
        print_json(report)
    else:
        for name, s in report["summary"].items():
            print(
                f"{name}: success {s['success_rate']:.0%} of {s['runs']} runs, grasp kept "
                f"{s['grasp_kept_rate']:.0%}, median RMS error {s['median_rms_position_error_mm']:.2f} mm"
            )
        print(f"written {path}", file=sys.stderr)
    return 0


def _synthesis(args):
    """The synthesis configuration: the paper's D-region unless --r / --mu change it."""
    if args.r is None and args.mu is None:
        return None

    config = SynthesisConfig()
    if args.r is not None:
        config = dataclasses.replace(config, region=dataclasses.replace(config.region, r=args.r))
    if args.mu is not None:
        config = dataclasses.replace(config, mu=args.mu)
    DRegion(config.region.alpha, config.region.theta_deg, config.region.r)  # validates
    return config


def _add_synthesis_args(parser):
    parser.add_argument(
        "--r", type=float, default=None, help="D-region disk radius of the synthesis (paper: 7)"
    )
    parser.add_argument(
        "--mu", type=float, default=None, help="normalisation bound mu of the synthesis (1)"
    )


def _positive(kind):
    def parse(text):
        value = kind(text)
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(text)
        return value

    parse.__name__ = f"positive {kind.__name__}"
    return parse


def _add_sim(subparsers, help_text):
    parser = subparsers.add_parser("sim", help=help_text, description=help_text)
    add_output_args(parser)
    _add_synthesis_args(parser)
    parser.add_argument("--ic", type=int, choices=(1, 2), default=1, help="initial condition (1)")
    parser.add_argument(
        "--controller",
        choices=CONTROLLER_CHOICES,
        default="feas",
        help="gain (feas: C^Xi_feas; opt is infeasible at the paper's region, docs/synthesis.md)",
    )
    parser.add_argument(
        "--delta", type=float, default=0.0, help="true contact-2 offset in mm, in [-4, 5] (0)"
    )
    parser.add_argument("--duration", type=_positive(float), default=6.0, help="seconds (6)")
    add_meshcat_args(parser, "live view and replay HTML")
    parser.set_defaults(run=run_sim)


def _add_figures(subparsers, help_text):
    parser = subparsers.add_parser("figures", help=help_text, description=help_text)
    add_output_args(parser)
    _add_synthesis_args(parser)
    parser.add_argument("--duration", type=_positive(float), default=6.0, help="seconds (6)")
    parser.add_argument(
        "--controllers",
        nargs="+",
        choices=CONTROLLER_CHOICES,
        default=list(CONTROLLER_CHOICES),
        help="controllers to draw (delta feas opt nominal)",
    )
    parser.set_defaults(run=run_figures_command)


def _add_montecarlo(subparsers, help_text):
    parser = subparsers.add_parser("montecarlo", help=help_text, description=help_text)
    add_output_args(parser)
    _add_synthesis_args(parser)
    parser.add_argument(
        "--runs", type=_positive(int), default=20, help="draws of (delta, x_o0) (20)"
    )
    parser.add_argument(
        "--workers", type=_positive(int), default=None, help="processes (default: one per core)"
    )
    parser.add_argument(
        "--scheduler", default=None, help="Dask scheduler ADDRESS (e.g. tcp://host:8786)"
    )
    parser.add_argument("--seed", type=int, default=0, help="campaign seed (0)")
    parser.add_argument("--duration", type=_positive(float), default=4.0, help="seconds (4)")
    parser.add_argument(
        "--controllers",
        nargs="+",
        choices=CONTROLLER_CHOICES,
        default=["delta", "feas"],
        help="controllers to compare (delta feas; opt is infeasible at the paper's region)",
    )
    parser.set_defaults(run=run_montecarlo_command)


CLOSED_LOOP_SUBCOMMANDS = {
    "sim": (_add_sim, "closed-loop contact simulation of one controller (paper Sec. IV-D)"),
    "figures": (
        _add_figures,
        "closed-loop figures: tracking, stroboscopic view, poles (Figs. 2-6)",
    ),
    "montecarlo": (_add_montecarlo, "Monte Carlo over delta and initial grasps: success rates"),
    "faults": (add_faults_subcommand, "closed loop under encoder noise, delay, saturation, ..."),
}


def _format_info(info) -> str:
    def mat(m, scale=1.0):
        return np.array2string(np.asarray(m) * scale, precision=4, suppress_small=True)

    g = info["geometry"]
    at = info["at_equilibrium"]
    sets = info["sets"]
    lines = [
        "Planar two-finger hand (SI units; lengths in mm where noted)",
        f"  finger 1 base {np.round(np.array(g.finger1_base) * 1e3, 3)} mm, links "
        f"{np.round(np.array(g.finger1_links) * 1e3, 3)} mm (mirrored)",
        f"  finger 2 base {np.round(np.array(g.finger2_base) * 1e3, 3)} mm, links "
        f"{np.round(np.array(g.finger2_links) * 1e3, 3)} mm",
        f"  fingertip radius {g.fingertip_radius * 1e3} mm, object 2 r0 = {2 * g.r0 * 1e3} mm, "
        f"gravity in plane {g.gravity_in_plane} m/s^2",
        "G(0) (eq. 30):",
        mat(info["grasp_map_G0"]),
        "J_h at q_eq:",
        mat(at["J_h"]),
        "object-level M at the equilibrium:",
        mat(at["M_object_level"]),
        f"tau_eq = {np.round(at['tau_eq'], 5)} N m (squeeze {at['squeeze_normal_force_N']} N)",
        "A_* at the equilibrium:",
        mat(at["A"]),
        "B_* at the equilibrium:",
        mat(at["B"]),
        f"eig(A_*) = {np.round(np.array(at['eig_A_real_imag']) @ [1, 1j], 3)}",
        f"Delta = {sets['Delta_m']} m, grid {sets['delta_grid_points']} points; "
        f"object y in {sets['object_y_m']} m",
        f"Xi acceptance rate {sets['xi_acceptance_rate']:.4f} "
        f"({sets['xi_acceptance_samples']} samples)",
    ]
    for units, est in info["lipschitz"].items():
        lines.append(
            f"Lipschitz ({units} units, {est['samples']} samples x {est['safety_factor']}): "
            f"L_A = {est['L_A']:.5g}, L_A~ = {est['L_A_tilde']:.5g}, L_B = {est['L_B']:.5g}"
        )
    lemma = info["lemma1_paper_units_mu1_theta30"]
    lines.append(
        f"Lemma 1 (paper units, mu = 1, theta = 30 deg): L = {lemma['L']:.5g}; "
        f"(L_1, L_2, L_3) = {np.round(lemma['L_1_L_2_L_3'], 2)}; "
        f"paper L_xi = {info['paper_L_xi']}"
    )
    return "\n".join(lines)


def run_info(args) -> int:
    info = hand_info(lipschitz_samples=args.lipschitz_samples, seed=args.seed)
    path = write_json(output_dir(args.out, "hand") / "info.json", info)
    if args.json:
        print_json(info)
    else:
        print(_format_info(info))
        print(f"written {path}", file=sys.stderr)
    return 0


def run_show(args) -> int:

    out = output_dir(args.out, "hand")
    figure = write_grasp_figure(out / "hand_grasps.png")
    result = {"figure": figure}
    if args.meshcat:
        meshcat = start_meshcat()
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
        result["replay"] = save_replay(meshcat, out / "hand_show.html")
        result["meshcat_url"] = meshcat.web_url()
    if args.json:
        print_json(result)
    else:
        print(f"figure written to {figure}")
    if args.meshcat:
        keep_meshcat_alive(meshcat, hold=not args.no_hold)
    return 0


def _add_info(subparsers, help_text):
    parser = subparsers.add_parser("info", help=help_text, description=help_text)
    add_output_args(parser)
    parser.add_argument(
        "--lipschitz-samples", type=int, default=2000, help="Xi samples for L_A, L_B (2000)"
    )
    parser.add_argument("--seed", type=int, default=0, help="sampler seed (0)")
    parser.set_defaults(run=run_info)


def _add_show(subparsers, help_text):
    parser = subparsers.add_parser("show", help=help_text, description=help_text)
    add_output_args(parser)
    add_meshcat_args(parser, "show in Meshcat and save a replay HTML")
    parser.set_defaults(run=run_show)


SUBCOMMANDS = {
    "info": (_add_info, "geometry, G, J_h, M, the linearization, sets and Lipschitz constants"),
    "show": (_add_show, "the hand and object at IC1/IC2: figure, Meshcat view and replay HTML"),
    **CLOSED_LOOP_SUBCOMMANDS,
}


def register(subparsers, name: str, help_text: str) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(name, help=help_text, description=help_text)
    commands = parser.add_subparsers(dest="subcommand", metavar="SUBCOMMAND", required=True)
    for add, sub_help in SUBCOMMANDS.values():
        add(commands, sub_help)
    return parser
