"""Figures of the closed loop (paper Figs. 2-6): tracking, the stroboscopic view with friction
cones, the closed-loop poles along the runs against the D-region, and ``run_figures``, which runs
both initial conditions for every controller and draws them."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
from robust_dexterity.models.hand import OUTWARD_NORMALS
from robust_dexterity.sims.common import output_dir, pyplot, save_figure, write_json
from robust_dexterity.sims.hand.closed_loop import (
    ClosedLoopConfig,
    ClosedLoopResult,
    run_closed_loop,
)
from robust_dexterity.sims.hand.gains import controller_gain, controller_params
from robust_dexterity.sims.hand.results import ControllerFigureMetrics, FiguresResult
from robust_dexterity.sims.hand.scene import draw_hand
from robust_dexterity.sims.parallel import run_tasks
from robust_dexterity.synthesis.dregion import DRegion, closed_loop_poles, region_outline
from robust_dexterity.synthesis.hand_dynamics import (
    OperatingPoints,
    fingertip_centres,
    grasp_closure_state,
    inverse_kinematics,
    linearize,
    object_acceleration,
)
from robust_dexterity.systems.object_controller import control_law

COLORS = {"delta": "C3", "feas": "C0", "opt": "C2", "nominal": "C7", "feas_max_decay": "C4"}


STYLES = {"delta": "--", "feas": "--", "opt": "-", "nominal": ":", "feas_max_decay": "-."}


LABELS = {
    "delta": r"$C^\Delta$",
    "feas": r"$C^\Xi_{feas}$",
    "opt": r"$C^\Xi_{opt}$",
    "nominal": "nominal PD",
    "feas_max_decay": r"$C^\Xi_{feas}$, largest decay",
}


def tracking_figure(results: dict, path, title: str):
    """x, y, theta of the object against the reference (paper Figs. 2, 3)."""
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    scale, units = (1e3, 1e3, 180 / math.pi), ("x (mm)", "y (mm)", "theta (deg)")
    reference_drawn = False
    for name, result in results.items():
        for k, ax in enumerate(axes):
            if not reference_drawn:
                ax.plot(
                    result.times, result.reference[:, k] * scale[k], "k-", lw=1.5, label="reference"
                )
            ax.plot(
                result.times,
                result.object_pose[:, k] * scale[k],
                STYLES[name],
                color=COLORS[name],
                label=LABELS[name],
            )
            ax.set_ylabel(units[k])
            ax.grid(True, alpha=0.3)
        reference_drawn = True
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    axes[0].set_title(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    return path


def stroboscopic_figure(result: ClosedLoopResult, path, title: str, n_frames: int = 7):
    """Object, fingers, contact forces and friction cones at evenly spaced times (paper Fig. 4)."""

    plt = pyplot()
    geometry = result.config.geometry
    mu = geometry.friction
    fig, ax = plt.subplots(figsize=(7, 6))
    # Frames over the move and the second after it (the object is at rest later).
    last = int(np.searchsorted(result.times, result.config.move_end + 1.0))
    last = min(len(result.times) - 1, max(last, 1))
    frames = np.linspace(0, last, n_frames).astype(int)
    force_scale = 10.0 / max(1e-9, float(result.contact[:, :, 0].max()))  # mm per N

    for j, k in enumerate(frames):
        shade = 0.25 + 0.75 * j / max(1, n_frames - 1)
        q, pose = result.joint_angles[k], result.object_pose[k]
        draw_hand(ax, q, pose, geometry, color=(shade, 0.1, 0.1))
        c, s = math.cos(pose[2]), math.sin(pose[2])
        rot = np.array([[c, -s], [s, c]])
        centres = fingertip_centres(q, geometry)
        for i in range(2):
            point = (centres[i] - geometry.fingertip_radius * rot @ OUTWARD_NORMALS[i]) * 1e3
            inward = -rot @ OUTWARD_NORMALS[i]
            tangent = np.array([-inward[1], inward[0]])
            length = 12.0
            for side in (-1, 1):
                edge = (inward + side * mu * tangent) / math.hypot(1, mu) * length
                ax.plot(
                    [point[0], point[0] + edge[0]],
                    [point[1], point[1] + edge[1]],
                    color="0.6",
                    lw=0.8,
                )
            force = result.contact[k, i, 4:6] * force_scale
            ax.annotate(
                "",
                xy=point + force,
                xytext=point,
                arrowprops={"arrowstyle": "->", "color": "g", "lw": 1.2},
            )
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(
        title + f"\n(green: contact forces, {force_scale:.0f} mm/N; grey: friction cones mu = {mu})"
    )
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    return path


def trajectory_poles(result: ClosedLoopResult, gain, stride: float = 0.1) -> np.ndarray:
    """Closed-loop poles eig(A(xi) - B(xi) L_c) of the design model (``hand_dynamics.linearize``)
    at operating points xi = (x_o(t), tau(t), delta) sampled along the run (as the paper's Figs. 5,
    6). Points whose pose admits no grasp are skipped."""

    step = max(1, round(stride / max(1e-9, result.config.log_period)))
    poles = []
    for k in range(0, len(result.times), step):
        try:
            xi = OperatingPoints(
                result.object_pose[k], result.torque[k], np.array([result.config.delta])
            )
            a, b, _ = linearize(xi, result.config.geometry)
        except ValueError:
            continue
        poles.append(closed_loop_poles(a, b, gain)[0])
    return np.array(poles).reshape(-1, 6)


def implemented_loop_poles(result: ClosedLoopResult, params, stride: float = 0.1) -> np.ndarray:
    """Poles of the closed loop as implemented, law (3) + (15) re-evaluating J_h, G_hat^+ and the
    squeeze at every state, on the reduced object-level model of ``synthesis.hand_dynamics`` (fixed
    contacts, true delta), linearized by central differences at the poses of the run (at rest, the
    reference at that pose)."""

    delta = result.config.delta
    fixed = dataclasses.replace(params, rolling_contacts=False)
    geometry = result.config.geometry

    def flow(x, reference):
        # The grasps are checked per pose below; q and q_dot are object_level_terms' own.
        q, q_dot = grasp_closure_state(x[:3], x[3:], delta, geometry)
        tau = control_law(q, q_dot, reference, fixed)[0]
        acceleration = object_acceleration(x[:3], x[3:], tau, delta, geometry, check=False)
        return np.concatenate([x[3:], acceleration])

    step = max(1, round(stride / max(1e-9, result.config.log_period)))
    poles, h, e3 = [], 1e-6, np.eye(3)
    for k in range(0, len(result.times), step):
        x = np.concatenate([result.object_pose[k], np.zeros(3)])
        try:
            # Raises if the pose or a perturbed one has no grasp.
            inverse_kinematics(x[:3] + h * np.vstack([np.zeros(3), e3, -e3]), delta, geometry)
            jac = np.column_stack(
                [(flow(x + h * e, x) - flow(x - h * e, x)) / (2 * h) for e in np.eye(6)]
            )
        except ValueError:  # no grasp at this pose in the reduced model
            continue
        poles.append(np.linalg.eigvals(jac))
    return np.array(poles).reshape(-1, 6)


def poles_figure(pole_sets: dict, path, title: str, region=None, implemented: dict | None = None):
    """Closed-loop poles along the trajectory with the D-region shaded (paper Figs. 5, 6): the
    paper's torques-held model and, when given, the implemented law's (the design model of the
    default gains, ``hand_dynamics.linearize_implemented``)."""

    plt = pyplot()
    region = DRegion() if region is None else region
    panels = [("paper's model (torques held, eqs. 4-10): A(xi) - B(xi) L_c", pole_sets)]
    if implemented:
        panels.append(
            (
                "implemented model (law (3) re-evaluated every tick; the default design model)",
                implemented,
            )
        )
    fig, axes = plt.subplots(1, len(panels), figsize=(7 * len(panels), 5), squeeze=False)
    boundary = region_outline(region)
    for ax, (subtitle, sets) in zip(axes[0], panels, strict=True):
        ax.fill(
            boundary.real,
            boundary.imag,
            color="0.85",
            label=f"D-region (alpha {region.alpha}, theta {region.theta_deg} deg, r {region.r})",
        )
        for name, poles in sets.items():
            if poles.size:
                ax.plot(
                    poles.real.ravel(),
                    poles.imag.ravel(),
                    ".",
                    ms=3,
                    color=COLORS[name],
                    label=LABELS[name],
                )
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlabel("Re s (1/s)")
        ax.set_ylabel("Im s (1/s)")
        ax.set_title(subtitle, fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    return path


def _analysed_run(task) -> tuple[ClosedLoopResult, np.ndarray, np.ndarray]:
    """One run of Figs. 2-6 with its design-model and implemented-loop poles (``task``: initial
    condition, gain, duration; top level so that pool workers can run it)."""
    ic, gain, duration = task
    params = controller_params(gain)
    result = run_closed_loop(ClosedLoopConfig(ic=ic, duration=duration), params)
    return result, trajectory_poles(result, gain), implemented_loop_poles(result, params)


def run_figures(
    out_dir="out",
    *,
    duration: float = 6.0,
    controllers=("delta", "feas", "opt", "nominal"),
    progress=True,
    synthesis=None,
    workers: int | None = None,
) -> FiguresResult:
    """Figs. 2-6 for every controller whose gain is available, plus the metrics table. The runs
    and their poles are computed on ``workers`` processes (default: one per core; 1: here)."""

    out = output_dir(Path(out_dir), "hand")
    gains, skipped = {}, {}
    for name in controllers:
        try:
            gains[name] = controller_gain(name, out_dir, synthesis)[0]
        except (RuntimeError, ValueError) as err:  # synthesis failure: report, draw the others
            skipped[name] = str(err)
    runs = [(ic, name) for ic in (1, 2) for name in gains]
    analysed, _ = run_tasks(
        _analysed_run,
        [(ic, gains[name], duration) for ic, name in runs],
        workers=workers,
        progress="closed-loop runs" if progress else None,
    )
    results, design_poles, implemented_poles = {1: {}, 2: {}}, {1: {}, 2: {}}, {1: {}, 2: {}}
    for (ic, name), (result, design, implemented) in zip(runs, analysed, strict=True):
        results[ic][name] = result
        design_poles[ic][name], implemented_poles[ic][name] = design, implemented
    figures, metrics = {}, {}
    poles = {}  # (controller, "ic1_design" ...) -> the largest real part
    for ic, fig_no in ((1, 2), (2, 3)):
        if results[ic]:
            figures[f"fig{fig_no}"] = tracking_figure(
                results[ic],
                out / f"closed_loop_tracking_ic{ic}.png",
                f"IC{ic}: object pose against the reference (paper Fig. {fig_no})",
            )
            pole_sets, implemented = design_poles[ic], implemented_poles[ic]
            figures[f"fig{fig_no + 3}"] = poles_figure(
                pole_sets,
                out / f"closed_loop_poles_ic{ic}.png",
                f"IC{ic}: closed-loop poles along the trajectory (paper Fig. {fig_no + 3})",
                region=None if synthesis is None else synthesis.region,
                implemented=implemented,
            )
            for name in pole_sets:
                for label, p in (("design", pole_sets[name]), ("implemented", implemented[name])):
                    poles[name, f"ic{ic}_{label}"] = float(p.real.max()) if p.size else None
    # Every controller with a gain ran at both initial conditions.
    for name in gains:
        metrics[name] = ControllerFigureMetrics(
            **{
                f"ic{ic}_{label}_max_pole_real": poles[name, f"ic{ic}_{label}"]
                for ic in (1, 2)
                for label in ("design", "implemented")
            },
            ic1=results[1][name].metrics,
            ic2=results[2][name].metrics,
        )
    # Fig. 4 shows C^Xi_opt; without it, the other Xi design, then whatever ran.
    strobe = next((n for n in ("opt", "feas") if n in results[2]), next(iter(results[2]), None))
    if strobe is not None:
        figures["fig4"] = stroboscopic_figure(
            results[2][strobe],
            out / "closed_loop_strobe_ic2.png",
            f"IC2, {LABELS[strobe]}: stroboscopic view (paper Fig. 4)",
        )
    summary = FiguresResult(
        figures=figures, metrics=metrics, skipped_controllers=skipped, strobe_controller=strobe
    )
    write_json(out / "closed_loop_metrics.json", summary)
    return summary


def montecarlo_figure(result, path) -> Path:
    """The Monte Carlo campaign (``montecarlo.run_monte_carlo``'s result): per controller and
    initial condition, the RMS position-error distribution of the completed runs (box: quartiles,
    whiskers 5-95 %) and the success and grasp-kept rates with their Clopper-Pearson intervals."""
    plt = pyplot()
    fig, (ax_rms, ax_rate) = plt.subplots(1, 2, figsize=(11, 4.2))
    names = list(result.controllers)
    positions, data, colors = [], [], []
    for i, name in enumerate(names):
        for j, ic in enumerate((1, 2)):
            values = [
                r.rms_position_error_mm
                for r in result.rows
                if r.controller == name and r.ic == ic and r.completed
            ]
            values = [v for v in values if v is not None and math.isfinite(v)]
            positions.append(3 * i + j)
            data.append(values or [math.nan])
            colors.append(COLORS.get(name, "k"))
    boxes = ax_rms.boxplot(
        data, positions=positions, widths=0.8, whis=(5, 95), showfliers=True, patch_artist=True
    )
    for patch, color, pos in zip(boxes["boxes"], colors, positions, strict=True):
        patch.set_facecolor(color)
        patch.set_alpha(0.35 if pos % 3 == 0 else 0.7)
    ax_rms.set_xticks([3 * i + 0.5 for i in range(len(names))])
    ax_rms.set_xticklabels([LABELS.get(n, n) for n in names])
    ax_rms.set_yscale("log")
    ax_rms.yaxis.set_major_formatter(plt.FuncFormatter(lambda y, _: f"{y:g}"))
    ax_rms.yaxis.set_minor_formatter(plt.FuncFormatter(lambda y, _: f"{y:g}"))
    ax_rms.set_ylabel("RMS position error (mm)")
    ax_rms.set_title("RMS error (light: around IC1, dark: around IC2)")
    ax_rms.grid(True, which="both", alpha=0.3)
    for i, name in enumerate(names):
        summary = result.summary[name]
        for j, ic in enumerate((1, 2)):
            rates = summary.by_ic[f"IC{ic}"]
            for k, (rate, (low, high)) in enumerate(
                (
                    (rates.success_rate, rates.success_ci99),
                    (rates.grasp_kept_rate, rates.grasp_kept_ci99),
                )
            ):
                x = 3 * i + j + (0.2 if k else -0.2)
                ax_rate.errorbar(
                    x,
                    rate,
                    yerr=[[rate - low], [high - rate]],
                    fmt="o" if k == 0 else "s",
                    color=COLORS.get(name, "k"),
                    mfc="white" if k else COLORS.get(name, "k"),
                    capsize=3,
                )
    ax_rate.set_xticks([3 * i + 0.5 for i in range(len(names))])
    ax_rate.set_xticklabels([LABELS.get(n, n) for n in names])
    ax_rate.set_ylim(-0.02, 1.02)
    ax_rate.set_ylabel("rate (99 % Clopper-Pearson)")
    ax_rate.set_title("success (filled) and grasp kept (open); IC1 left, IC2 right")
    ax_rate.grid(True, alpha=0.3)
    fig.suptitle(
        f"Monte Carlo: {result.runs} draws of (delta, x_o0) x {len(names)} controllers, "
        f"{result.duration_s:g} s each"
    )
    fig.tight_layout()
    return save_figure(fig, path)
