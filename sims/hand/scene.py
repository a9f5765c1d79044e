"""The planar two-finger hand as a scene (paper Sec. II and IV): its facts at the design
equilibrium (``hand_info``), its drawing, the grasp path from IC1 to IC2 and the Meshcat scene."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from pydrake.geometry import MeshcatVisualizer
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder
from robust_dexterity.models.hand import (
    Q_EQ,
    Q_IC2,
    XO_EQ,
    XO_IC2,
    HandGeometry,
    add_hand_and_object,
    paper_motion_poses,
)
from robust_dexterity.sims.common import pyplot, save_figure
from robust_dexterity.sims.hand.results import (
    Clearances,
    Equilibrium,
    GraspPoints,
    HandGrasps,
    HandInfo,
    HandMasses,
    Lemma1Constants,
    LipschitzEstimate,
    UncertaintySets,
)
from robust_dexterity.synthesis.grasp import DELTA_RANGE, G_HAT, G_HAT_PINV, N_G_HAT
from robust_dexterity.synthesis.hand_dynamics import (
    OperatingPoints,
    equilibrium_torques,
    inverse_kinematics,
    linearize,
    object_level_terms,
)
from robust_dexterity.synthesis.lipschitz import (
    PAPER_L_XI,
    estimate_lipschitz,
    lemma1_constraint_constants,
    lemma1_lipschitz,
)
from robust_dexterity.synthesis.scenarios import (
    F_N_NOMINAL,
    NORMAL_FORCE_RANGE,
    POSE_BOX,
    Q_BOX,
    Y_RANGE,
    delta_grid,
    sample_scenarios,
)

GRASPS = {"IC1": (Q_EQ, XO_EQ), "IC2": (Q_IC2, XO_IC2)}


def grasp_points(q, x_o, geometry: HandGeometry) -> GraspPoints:
    """The planar points of a grasp in mm: each finger's [base, middle joint, fingertip centre]
    and the object's four corners, so the drawing can be checked numerically."""
    points = geometry.finger_points(q) * 1e3
    return GraspPoints(
        finger_1=points[0].tolist(),
        finger_2=points[1].tolist(),
        object_corners=(geometry.object_corners(x_o) * 1e3).tolist(),
    )


def _segment_distance(p0, p1, a0, a1) -> float:
    """Distance between planar segments p0-p1 and a0-a1 (0 when they intersect)."""

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    if cross(p0, p1, a0) * cross(p0, p1, a1) < 0 and cross(a0, a1, p0) * cross(a0, a1, p1) < 0:
        return 0.0

    def point(x, a, b):
        ab = b - a
        t = np.clip((x - a) @ ab / (ab @ ab), 0.0, 1.0)
        return float(np.linalg.norm(x - a - t * ab))

    return min(point(p0, a0, a1), point(p1, a0, a1), point(a0, p0, p1), point(a1, p0, p1))


def motion_paths(n: int = 41) -> dict:
    """Object poses (n, 3) along the paper's motions: IC1 -> IC2 (the grasp path) and the move of
    Sec. IV-D from IC1 and from IC2, straight lines in x_o (``models.hand.paper_motion_poses``)."""
    poses = paper_motion_poses(n)
    return {"IC1->IC2": poses[:n], "IC1 move": poses[n : 2 * n], "IC2 move": poses[2 * n :]}


def hand_clearances(geometry: HandGeometry, poses) -> dict:
    """Smallest distances (m) over object poses (n, 3), fingers at IK(pose): between any link of
    finger 1 and any link of finger 2 (0: they cross), and between any link and the object
    rectangle (a link ending inside it counts as -1: it passes through). Links are the segments
    base-middle joint and middle joint-fingertip centre; the fingertip disc itself touches the
    face, so the distal segment's distance to the object is at most the fingertip radius."""
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    q = inverse_kinematics(poses, 0.0, geometry)
    fingers, link_object = math.inf, math.inf
    for x_o, q_k in zip(poses, q, strict=True):
        pts = geometry.finger_points(q_k)
        corners = geometry.object_corners(x_o)
        links = [(pts[i][j], pts[i][j + 1]) for i in range(2) for j in range(2)]
        for a in links[:2]:
            for b in links[2:]:
                fingers = min(fingers, _segment_distance(*a, *b))
        c, s = math.cos(x_o[2]), math.sin(x_o[2])
        for a, b in links:
            inside = False
            for p in (a, b):
                local = np.array([[c, s], [-s, c]]) @ (p - x_o[:2])
                inside |= abs(local[0]) < geometry.r0 and abs(local[1]) < geometry.object_height / 2
            edges = [_segment_distance(a, b, corners[k], corners[(k + 1) % 4]) for k in range(4)]
            link_object = min(link_object, -1.0 if inside else min(edges))
    return {"between_fingers_m": fingers, "link_to_object_m": link_object}


def hand_info(
    *, lipschitz_samples: int = 2000, acceptance_samples: int = 20000, seed: int = 0
) -> HandInfo:
    """Geometry, G, J_h, M and the linearization at the design equilibrium, the uncertainty sets,
    the Xi acceptance rate and the Lipschitz constants (its JSON: ``to_jsonable``)."""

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
    return HandInfo(
        geometry=geometry,
        masses_kg=HandMasses(
            links=geometry.link_masses,
            object=geometry.object_mass,
            object_izz=geometry.object_inertia,
        ),
        grasps=HandGrasps(
            q_eq=Q_EQ,
            x_o_eq=XO_EQ,
            q_ic2=Q_IC2,
            x_o_ic2=XO_IC2,
            mount_tilt_deg=math.degrees(geometry.mount_tilt),
            **{name: grasp_points(q, x_o, geometry) for name, (q, x_o) in GRASPS.items()},
        ),
        clearances_mm_along_motions={
            name: Clearances(**{k: v * 1e3 for k, v in hand_clearances(geometry, poses).items()})
            for name, poses in motion_paths().items()
        },
        grasp_map_G0=G_HAT,
        grasp_pinv_G0=G_HAT_PINV,
        grasp_null_space_G0=N_G_HAT[:, 0],
        at_equilibrium=Equilibrium(
            J_h=terms.J_h,
            M_object_level=terms.M,
            tau_eq=tau_eq,
            squeeze_normal_force_N=F_N_NOMINAL,
            A=a,
            B=b,
            V=v,
            eig_A_real_imag=[[e.real, e.imag] for e in np.linalg.eigvals(a)],
        ),
        sets=UncertaintySets(
            Delta_m=DELTA_RANGE,
            delta_grid_points=len(grid),
            q_box_rad=np.stack(Q_BOX, axis=-1),
            object_y_m=Y_RANGE,
            pose_proposal_box=np.stack(POSE_BOX, axis=-1),
            normal_force_N=NORMAL_FORCE_RANGE,
            xi_acceptance_rate=xi.acceptance_rate,
            xi_acceptance_samples=acceptance_samples,
        ),
        lipschitz={
            units: LipschitzEstimate(
                L_A=est.L_A,
                L_A_tilde=est.L_A_tilde,
                L_B=est.L_B,
                samples=est.n_samples,
                safety_factor=est.safety_factor,
            )
            for units, est in lipschitz.items()
        },
        lemma1_paper_units_mu1_theta30=Lemma1Constants(
            L=lemma1_lipschitz(paper.L_A_tilde, paper.L_B, 1.0, theta),
            L_1_L_2_L_3=lemma1_constraint_constants(paper.L_A_tilde, paper.L_B, 1.0, theta),
        ),
        paper_L_xi=PAPER_L_XI,
    )


def grasp_path(n_frames: int = 60):
    """Object poses and grasps from IC1 to IC2 (straight line in x_o), for the replay."""

    s = np.linspace(0.0, 1.0, n_frames)[:, None]
    x_o = (1 - s) * XO_EQ + s * XO_IC2
    return x_o, inverse_kinematics(x_o)


def draw_hand(ax, q, x_o, geometry=None, *, color="C3", label=None):
    """Draws both fingers, fingertip discs and the object (mm) on a matplotlib axis."""
    import matplotlib.patches as patches

    geometry = HandGeometry() if geometry is None else geometry
    for i, pts in enumerate(geometry.finger_points(q) * 1e3):
        tip = pts[2] / 1e3
        ax.plot(
            pts[:, 0], pts[:, 1], "-o", color=color, lw=2, ms=3, label=label if i == 0 else None
        )
        ax.add_patch(
            patches.Circle(tip * 1e3, geometry.fingertip_radius * 1e3, fill=False, color=color)
        )
    ax.add_patch(
        patches.Polygon(geometry.object_corners(x_o) * 1e3, closed=True, fill=False, color="k")
    )


def write_grasp_figure(path: Path) -> Path:
    plt = pyplot()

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
    save_figure(fig, path, dpi=120)
    return path


def build_hand_scene(meshcat=None):
    """Diagram with the hand plant and scene graph (and a Meshcat visualizer when given)."""

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    handles = add_hand_and_object(plant)
    plant.Finalize()
    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    diagram = builder.Build()
    return diagram, plant, handles, visualizer
