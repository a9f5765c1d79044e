"""``rdex hand ...``: the planar two-finger hand of the scenario-LMI paper (Sec. II and IV).

Subcommands live in SUBCOMMANDS (name -> (adder, help)); each adder builds its parser and sets
``args.run``. Add a subcommand by writing ``_add_<name>(subparsers, help_text)`` and one line there.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from sims.common import (
    add_meshcat_args,
    add_output_args,
    keep_meshcat_alive,
    output_dir,
    print_json,
    save_replay,
    start_meshcat,
    write_json,
)
from sims.hand_closed_loop_cli import CLOSED_LOOP_SUBCOMMANDS


def hand_info(*, lipschitz_samples: int = 2000, acceptance_samples: int = 20000, seed: int = 0):
    """Geometry, G, J_h, M and the linearization at the design equilibrium, the uncertainty sets,
    the Xi acceptance rate and the Lipschitz constants, as one JSON-able dict."""
    from models.hand import Q_EQ, Q_IC2, XO_EQ, XO_IC2, HandGeometry
    from synthesis.grasp import DELTA_RANGE, G_HAT, G_HAT_PINV, N_G_HAT
    from synthesis.hand_dynamics import (
        OperatingPoints,
        equilibrium_torques,
        linearize,
        object_level_terms,
    )
    from synthesis.lipschitz import (
        PAPER_L_XI,
        estimate_lipschitz,
        lemma1_constraint_constants,
        lemma1_lipschitz,
    )
    from synthesis.scenarios import (
        F_N_NOMINAL,
        NORMAL_FORCE_RANGE,
        POSE_BOX,
        Q_BOX,
        Y_RANGE,
        delta_grid,
        sample_scenarios,
    )

    geometry = HandGeometry()
    terms = object_level_terms(XO_EQ)
    grid = delta_grid()
    tau_eq = equilibrium_torques(XO_EQ, 0.0, F_N_NOMINAL)
    (a,), (b,), (v,) = linearize(OperatingPoints(XO_EQ, tau_eq, 0.0))
    xi = sample_scenarios("xi", acceptance_samples, seed)
    lipschitz = {
        units: estimate_lipschitz(lipschitz_samples, seed, units) for units in ("paper", "SI")
    }
    theta = math.radians(30.0)  # the paper's D-region angle (Sec. IV-C)
    paper = lipschitz["paper"]
    return {
        "geometry": geometry,
        "masses_kg": {
            "links": geometry.link_masses,
            "object": geometry.object_mass,
            "object_izz": geometry.object_inertia,
        },
        "grasps": {"q_eq": Q_EQ, "x_o_eq": XO_EQ, "q_ic2": Q_IC2, "x_o_ic2": XO_IC2},
        "grasp_map_G0": G_HAT,
        "grasp_pinv_G0": G_HAT_PINV,
        "grasp_null_space_G0": N_G_HAT[:, 0],
        "at_equilibrium": {
            "J_h": terms.J_h,
            "M_object_level": terms.M,
            "tau_eq": tau_eq,
            "squeeze_normal_force_N": F_N_NOMINAL,
            "A": a,
            "B": b,
            "V": v,
            "eig_A_real_imag": [[e.real, e.imag] for e in np.linalg.eigvals(a)],
        },
        "sets": {
            "Delta_m": DELTA_RANGE,
            "delta_grid_points": len(grid),
            "q_box_rad": np.stack(Q_BOX, axis=-1),
            "object_y_m": Y_RANGE,
            "pose_proposal_box": np.stack(POSE_BOX, axis=-1),
            "normal_force_N": NORMAL_FORCE_RANGE,
            "xi_acceptance_rate": xi.acceptance_rate,
            "xi_acceptance_samples": acceptance_samples,
        },
        "lipschitz": {
            units: {
                "L_A": est.L_A,
                "L_A_tilde": est.L_A_tilde,
                "L_B": est.L_B,
                "samples": est.n_samples,
                "safety_factor": est.safety_factor,
            }
            for units, est in lipschitz.items()
        },
        "lemma1_paper_units_mu1_theta30": {
            "L": lemma1_lipschitz(paper.L_A_tilde, paper.L_B, 1.0, theta),
            "L_1_L_2_L_3": lemma1_constraint_constants(paper.L_A_tilde, paper.L_B, 1.0, theta),
        },
        "paper_L_xi": PAPER_L_XI,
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


def grasp_path(n_frames: int = 60):
    """Object poses and grasps from IC1 to IC2 (straight line in x_o), for the replay."""
    from models.hand import XO_EQ, XO_IC2
    from synthesis.hand_dynamics import inverse_kinematics

    s = np.linspace(0.0, 1.0, n_frames)[:, None]
    x_o = (1 - s) * XO_EQ + s * XO_IC2
    return x_o, inverse_kinematics(x_o)


def draw_hand(ax, q, x_o, geometry=None, *, color="C3", label=None):
    """Draws both fingers, fingertip discs and the object (mm) on a matplotlib axis."""
    import matplotlib.patches as patches

    from models.hand import FINGER_MIRRORED, HandGeometry

    geometry = HandGeometry() if geometry is None else geometry
    for i in range(2):
        base = np.array(geometry.bases[i])
        qa, qb = q[2 * i], q[2 * i + 1]
        sign = -1.0 if FINGER_MIRRORED[i] else 1.0
        l1, l2 = geometry.links[i]
        elbow = base + l1 * np.array([sign * np.cos(qa), np.sin(qa)])
        tip = elbow + l2 * np.array([sign * np.cos(qa + qb), np.sin(qa + qb)])
        pts = np.array([base, elbow, tip]) * 1e3
        ax.plot(
            pts[:, 0], pts[:, 1], "-o", color=color, lw=2, ms=3, label=label if i == 0 else None
        )
        ax.add_patch(
            patches.Circle(tip * 1e3, geometry.fingertip_radius * 1e3, fill=False, color=color)
        )
    w, h = 2 * geometry.r0 * 1e3, geometry.object_height * 1e3
    corners = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2
    c, s = math.cos(x_o[2]), math.sin(x_o[2])
    rot = np.array([[c, -s], [s, c]])
    ax.add_patch(
        patches.Polygon(
            corners @ rot.T + np.array(x_o[:2]) * 1e3,
            closed=True,
            fill=False,
            color="k",
        )
    )


def write_grasp_figure(path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from models.hand import Q_EQ, Q_IC2, XO_EQ, XO_IC2

    fig, ax = plt.subplots(figsize=(6, 6))
    draw_hand(ax, Q_EQ, XO_EQ, color="C3", label="IC1 = (q_eq, x_o,eq)")
    draw_hand(ax, Q_IC2, XO_IC2, color="C0", label="IC2")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title("Planar two-finger hand: the paper's two grasps")
    ax.legend(loc="upper right", fontsize="small")
    ax.grid(True, alpha=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def build_hand_scene(meshcat=None):
    """Diagram with the hand plant and scene graph (and a Meshcat visualizer when given)."""
    from pydrake.geometry import MeshcatVisualizer
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from models.hand import add_hand_and_object

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    handles = add_hand_and_object(plant)
    plant.Finalize()
    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    diagram = builder.Build()
    return diagram, plant, handles, visualizer


def run_show(args) -> int:
    from models.hand import Q_EQ, XO_EQ, set_hand_state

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
    # Closed loop (issue 6): sim, figures, montecarlo.
    **CLOSED_LOOP_SUBCOMMANDS,
}


def register(subparsers, name: str, help_text: str) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(name, help=help_text, description=help_text)
    commands = parser.add_subparsers(dest="subcommand", metavar="SUBCOMMAND", required=True)
    for add, sub_help in SUBCOMMANDS.values():
        add(commands, sub_help)
    return parser
