"""Baxter under the robust viability filter, the figures (Figs. 2.12-2.17 and 2.24/2.25 style)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from robust_dexterity.models import baxter
from robust_dexterity.sims.common import pyplot, save_figure
from robust_dexterity.sims.viability.arm import ArmRun
from robust_dexterity.synthesis.viability import is_viable

# ------------------------------------------------------------------------------------------------
# Figures
# ------------------------------------------------------------------------------------------------


def _series(run: ArmRun, joint: int):
    """Time, position and velocity samples of one joint (fine samples for multibody runs)."""
    if run.fine_t is not None:
        n = run.handles.limits.n_joints
        return run.fine_t, run.fine_x[joint], run.fine_x[n + joint]
    return run.t, run.q[joint], run.v[joint]


def plot_joint_time(runs: dict[str, ArmRun], joint: int, path: Path, title: str) -> Path:
    """Figs. 2.12/2.14/2.16 style: q, v and the command with its bounds, one column per method."""
    plt = pyplot()
    methods = list(runs)
    fig, axes = plt.subplots(
        3, len(methods), figsize=(4.2 * len(methods), 7.5), squeeze=False, sharex=True
    )
    for col, method in enumerate(methods):
        run = runs[method]
        limits = run.handles.limits
        t, q, v = _series(run, joint)
        ax = axes[0, col]
        ax.plot(t, q, color="C0", label="q")
        for bound in (limits.q_min[joint], limits.q_max[joint]):
            ax.axhline(bound, color="k", ls="--", lw=0.8)
        ax.set_title(f"{method}")
        ax.set_ylabel("q [rad]")
        ax = axes[1, col]
        ax.plot(t, v, color="C1")
        for bound in (-limits.v_max[joint], limits.v_max[joint]):
            ax.axhline(bound, color="k", ls="--", lw=0.8)
        ax.set_ylabel("v [rad/s]")
        ax = axes[2, col]
        ts = run.t[:-1]
        ax.step(ts, run.a[joint], where="post", color="C2", label="command a")
        ax.step(
            ts, run.a[joint] + run.w[joint], where="post", color="C2", alpha=0.35, label="a + w"
        )
        ax.step(ts, run.lb[joint], where="post", color="C3", lw=0.8, label="lb")
        ax.step(ts, run.ub[joint], where="post", color="C4", lw=0.8, label="ub")
        ax.set_ylabel("a [rad/s^2]")
        ax.set_xlabel("t [s]")
        if col == 0:
            ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(f"{title}: joint {baxter.ARM_JOINT_NAMES[joint]}")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=110)
    return path


def plot_state_space(runs: dict[str, ArmRun], joint: int, path: Path, title: str) -> Path:
    """Figs. 2.13/2.15/2.17 style: the (q, v) trajectory of one joint with the box of limits and
    the boundaries of the nominal (w = 0) and robust viability kernels."""
    plt = pyplot()
    methods = list(runs)
    fig, axes = plt.subplots(1, len(methods), figsize=(4.2 * len(methods), 4.0), squeeze=False)
    any_run = next(iter(runs.values()))
    limits = any_run.handles.limits.select(joint)
    w = any_run.handles.w_max[joint]
    span_q = limits.q_max[0] - limits.q_min[0]
    qs = np.linspace(limits.q_min[0] - 0.15 * span_q, limits.q_max[0] + 0.15 * span_q, 301)
    vs = np.linspace(-1.4 * limits.v_max[0], 1.4 * limits.v_max[0], 241)
    Q, V = np.meshgrid(qs, vs)
    nominal = is_viable(Q.ravel(), V.ravel(), limits, 0.0).reshape(Q.shape)
    robust = is_viable(Q.ravel(), V.ravel(), limits, w).reshape(Q.shape)
    for col, method in enumerate(methods):
        ax = axes[0, col]
        ax.contour(Q, V, nominal.astype(float), levels=[0.5], colors="C7", linewidths=1.0)
        ax.contour(Q, V, robust.astype(float), levels=[0.5], colors="C3", linewidths=1.2)
        ax.plot([], [], color="C7", label="kernel, w = 0")
        ax.plot([], [], color="C3", label=f"robust kernel, w = {w:.3g}")
        ax.add_patch(
            plt.Rectangle(
                (limits.q_min[0], -limits.v_max[0]),
                span_q,
                2 * limits.v_max[0],
                fill=False,
                ls="--",
                color="k",
                lw=0.8,
            )
        )
        _, q, v = _series(runs[method], joint)
        ax.plot(q, v, color="C0", lw=1.0, label="trajectory")
        ax.plot(q[:1], v[:1], "o", color="C0", ms=4)
        ax.set_title(method)
        ax.set_xlabel("q [rad]")
        ax.set_ylabel("v [rad/s]")
        if col == 0:
            ax.legend(fontsize=7, loc="lower left")
    fig.suptitle(f"{title}: joint {baxter.ARM_JOINT_NAMES[joint]} state space")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


def end_effector_positions(run: ArmRun) -> np.ndarray:
    """World positions (3 x (K + 1)) of the driven end effector at the control instants."""
    model = run.handles.model_plant
    context = model.CreateDefaultContext()
    positions = []
    for k in range(run.t.size):
        model.SetPositions(context, run.q[:, k])
        positions.append(run.handles.ee_frame.CalcPoseInWorld(context).translation())
    return np.array(positions).T


def plot_cartesian(runs: dict[str, ArmRun], path: Path, title: str) -> Path:
    """Figs. 2.24/2.25 style: end-effector position against the target and the desired vs the
    realized (bounded) end-effector linear acceleration, one column per method."""
    plt = pyplot()
    methods = list(runs)
    fig, axes = plt.subplots(
        2, len(methods), figsize=(4.2 * len(methods), 6.0), squeeze=False, sharex=True
    )
    for col, method in enumerate(methods):
        run = runs[method]
        p = end_effector_positions(run)
        target = run.handles.ee_target.translation()
        ax = axes[0, col]
        for i, axis in enumerate("xyz"):
            ax.plot(run.t, p[i], color=f"C{i}", label=axis)
            ax.axhline(target[i], color=f"C{i}", ls=":", lw=0.8)
        ax.set_title(method)
        ax.set_ylabel("EE position [m] (dotted: target)")
        if col == 0:
            ax.legend(fontsize=7)
        ax = axes[1, col]
        ts = run.t[:-1]
        for i, axis in enumerate("xyz"):
            ax.plot(ts, run.ee_desired[3 + i], color=f"C{i}", alpha=0.35)
            ax.plot(ts, run.ee_commanded[3 + i], color=f"C{i}", label=axis)
        ax.set_ylabel("EE accel. [m/s^2] (faint: desired)")
        ax.set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path
