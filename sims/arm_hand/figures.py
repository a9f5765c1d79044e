"""Baxter carrying the hand, the figures: the arm's joints against their limits and the object's
tracking with the contact forces against the friction cones."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from robust_dexterity.models import baxter
from robust_dexterity.models.hand import HandGeometry
from robust_dexterity.sims.arm_hand.diagram import ArmHandRun
from robust_dexterity.sims.common import pyplot, save_figure
from robust_dexterity.systems.contact_monitor import FIELDS_PER_CONTACT


def plot_joint_bounds(run: ArmHandRun, path: Path) -> Path:
    """Arm joints against their limits: (q - q_min) / (q_max - q_min) in [0, 1], |v| / v_max <= 1."""
    plt = pyplot()
    lim = run.handles.limits
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    span = (lim.q_max - lim.q_min)[:, None]
    for i, name in enumerate(baxter.ARM_JOINT_NAMES):
        style = "-" if i < 7 else ":"
        axes[0].plot(run.t, (run.q_arm[i] - lim.q_min[i]) / span[i], style, lw=1, label=name)
        axes[1].plot(run.t, np.abs(run.v_arm[i]) / lim.v_max[i], style, lw=1)
    for ax, (lo, hi) in zip(axes, [(0.0, 1.0), (None, 1.0)], strict=True):
        for bound in (lo, hi):
            if bound is not None:
                ax.axhline(bound, color="k", ls="--", lw=0.8)
    axes[0].set_ylabel("(q - q_min) / (q_max - q_min)")
    axes[1].set_ylabel("|v| / v_max")
    axes[1].set_xlabel("t [s]")
    axes[0].legend(fontsize=6, ncol=7, loc="upper center")
    axes[0].set_title("Baxter carrying the hand: arm joints inside their limits (dashed)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=110)
    return path


def plot_object(runs: dict[str, ArmHandRun], path: Path) -> Path:
    """Object tracking in the hand frame and the contact forces against the friction cones, for
    every run (controller x arm moving / still)."""
    plt = pyplot()
    mu = HandGeometry().friction
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ref = max(runs.values(), key=lambda r: r.t.size)
    styles = ("-", "--", ":", "-.")
    for k, unit, scale in (
        (0, "x [mm]", 1e3),
        (1, "y [mm]", 1e3),
        (2, "theta [deg]", 180 / math.pi),
    ):
        ax = axes[k]
        ax.plot(ref.t, scale * ref.reference[k], "k", lw=2.0, alpha=0.25, label="reference")
        for n, (name, run) in enumerate(runs.items()):
            ax.plot(run.t, scale * run.x_o[k], styles[n % 4], color=f"C{n}", lw=1, label=name)
        ax.set_ylabel(f"object {unit}")
    axes[0].legend(fontsize=7, ncol=2)
    ax = axes[3]
    for n, (name, run) in enumerate(runs.items()):
        fn = run.contact[0::FIELDS_PER_CONTACT]
        ft = run.contact[1::FIELDS_PER_CONTACT]
        ratio = np.where(fn > 1e-6, ft / (mu * np.maximum(fn, 1e-12)), np.nan)
        ax.plot(run.t, np.fmax(ratio[0], ratio[1]), styles[n % 4], color=f"C{n}", lw=1, label=name)
    ax.axhline(1.0, color="k", ls="--", lw=0.8)
    margins = {run.cone_margin for run in runs.values() if run.cone_margin is not None}
    for margin in margins:
        # The scenario controller's internal-force QP keeps its commanded forces inside
        # cone_margin * mu: a ratio at this line is the squeeze raised just enough.
        ax.axhline(margin, color="C0", ls=":", lw=0.8)
        ax.text(0.0, margin + 0.02, "scenario's commanded cone", color="C0", fontsize=7)
    ax.legend(fontsize=7, ncol=2, loc="lower right")
    ax.set_xlabel("t [s]")
    axes[0].set_title("Object in the hand frame; contact forces against the friction cones")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path
