"""Baxter under the robust viability filter, the study: violation metrics, the gap of the real
plant to ``q'' = a + w``, the runs of every method on every plant and their tables (Sec. 2.4.2).

Every run compares the naive, viability and robust bounds and reports, per method: the largest
position violation (rad, at any instant), the largest velocity violation (rad/s) and the number of
control steps in violation.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from robust_dexterity.models import baxter
from robust_dexterity.sims.common import OMIT_IF_NONE, save_replay
from robust_dexterity.sims.viability.arm import (
    PLANTS,
    ArmCartesianParams,
    ArmJointParams,
    ArmRun,
    build_arm_cartesian_diagram,
    build_arm_joint_diagram,
    simulate,
)
from robust_dexterity.sims.viability.arm_figures import (
    plot_cartesian,
    plot_joint_time,
    plot_state_space,
)
from robust_dexterity.sims.viability.tables import ViolationRow, format_table
from robust_dexterity.synthesis.viability import (
    METHODS,
    discrete_time_condition,
    sampled_step_violations,
    step_violations,
    violation_summary,
)


def violation_metrics(run: ArmRun) -> dict:
    """Max position violation (rad, at any instant), max velocity violation (rad/s), steps in
    violation, and which joint violated most.

    Ideal plant: exact, from the closed-form trajectory within each step. Multibody plant: on the
    fine samples, grouped by control step.
    """
    limits = run.handles.limits
    dt = run.handles.dt
    steps = run.a.shape[1]
    if run.fine_t is None:
        position, velocity = step_violations(run.q, run.v, run.a + run.w, limits, dt)
    else:
        n = limits.n_joints
        position, velocity = sampled_step_violations(
            run.fine_t, run.fine_x[:n], run.fine_x[n:], limits, dt, steps
        )
    summary = violation_summary(position, velocity)
    worst_joint = int(np.argmax(np.maximum(position.max(axis=1), velocity.max(axis=1))))
    return {
        **summary,
        "worst_joint": baxter.ARM_JOINT_NAMES[worst_joint]
        if summary["steps_in_violation"]
        else None,
        "per_joint_max_position_violation": position.max(axis=1),
        "per_joint_max_velocity_violation": velocity.max(axis=1),
    }


def acceleration_gap(run: ArmRun) -> dict:
    """How far the real plant's motion is from the ideal ``q'' = a + w`` (multibody runs only).

    * ``instantaneous``: ``max |vdot(t) - (a_k + w_k)|`` over the fine samples, per joint.
    * ``per_step``: the acceleration error that, added to ``a_k + w_k`` for a whole step, would
      reproduce the real velocity change and the real position change of that step (the
      larger of the two), per joint. This is the extra disturbance the bounds must cover.
    * ``covering_w_max``: injected ``w_max`` + ``per_step``; ``covering_ratio`` its ratio to
      ``a_max``, next to the ratio the discrete-time condition admits.
    """
    if run.fine_t is None:
        raise ValueError("acceleration_gap needs a multibody run (fine samples)")
    h = run.handles
    dt = h.dt
    steps = run.a.shape[1]
    c = run.a + run.w
    step_of = np.clip((run.fine_t / dt - 1e-9).astype(int), 0, steps - 1)
    inside = run.fine_t > 1e-12  # the t = 0 sample precedes the first update
    instantaneous = np.abs(run.fine_vdot[:, inside] - c[:, step_of[inside]]).max(axis=1)
    dv = (run.v[:, 1:] - run.v[:, :-1]) / dt - c
    dq = 2.0 * (run.q[:, 1:] - run.q[:, :-1] - dt * run.v[:, :-1]) / dt**2 - c
    per_step = np.maximum(np.abs(dv), np.abs(dq)).max(axis=1)
    covering = h.injected_w_max + per_step
    admissible = discrete_time_condition(h.limits, dt).admissible_ratio
    return {
        "instantaneous": instantaneous,
        "per_step": per_step,
        "covering_w_max": covering,
        "covering_ratio": covering / h.limits.a_max,
        "admissible_ratio": admissible,
        "max_instantaneous": float(instantaneous.max()),
        "max_per_step": float(per_step.max()),
        "max_per_step_joint": baxter.ARM_JOINT_NAMES[int(np.argmax(per_step))],
        "worst_joint": baxter.ARM_JOINT_NAMES[int(np.argmax(per_step / h.limits.a_max))],
        "max_per_step_over_a_max": float((per_step / h.limits.a_max).max()),
    }


# ------------------------------------------------------------------------------------------------
# Runs, tables, entry points
# ------------------------------------------------------------------------------------------------


@dataclass
class GapSummary:
    """The multibody plant's gap to ``q'' = a + w`` (:func:`acceleration_gap`), per method."""

    max_instantaneous: float  # rad/s^2
    max_per_step: float  # rad/s^2
    max_per_step_joint: str
    max_per_step_over_a_max: float
    worst_joint: str  # relative to a_max
    per_step: dict[str, float]  # rad/s^2, per joint
    covering_ratio: dict[str, float]  # w_max / a_max that would cover it, per joint
    covered_by_admissible_w_max: bool


@dataclass
class PlantEntry:
    """One plant's tables (per method); the optional entries are left out of the JSON while
    None."""

    table: dict[str, ViolationRow] = field(default_factory=dict)
    realtime_factor: dict[str, float] = field(default_factory=dict)
    acceleration_gap: dict[str, GapSummary] | None = field(default=None, metadata=OMIT_IF_NONE)
    replays: dict[str, Path] | None = field(default=None, metadata=OMIT_IF_NONE)
    plotted_joint: str | None = field(default=None, metadata=OMIT_IF_NONE)  # Cartesian


@dataclass
class ArmStudyResult:
    """:func:`run_arm_joint` / :func:`run_arm_cartesian`'s result (its JSON: ``<name>.json``)."""

    scenario: str  # arm_joint | arm_cartesian
    disturbance: str
    name: str  # <scenario>_<disturbance>, the stem of the files
    params: dict  # dataclasses.asdict of the params (q0 None spelled out)
    plants: dict[str, PlantEntry] = field(default_factory=dict)
    w_max: dict[str, float] = field(default_factory=dict)  # the filter's, per joint
    injected_w_max: dict[str, float] = field(default_factory=dict)
    w_max_capped_joints: list[str] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)


def _gap_summary(gap: dict) -> GapSummary:
    return GapSummary(
        max_instantaneous=gap["max_instantaneous"],
        max_per_step=gap["max_per_step"],
        max_per_step_joint=gap["max_per_step_joint"],
        max_per_step_over_a_max=gap["max_per_step_over_a_max"],
        worst_joint=gap["worst_joint"],
        per_step=dict(zip(baxter.ARM_JOINT_NAMES, gap["per_step"], strict=True)),
        covering_ratio=dict(zip(baxter.ARM_JOINT_NAMES, gap["covering_ratio"], strict=True)),
        covered_by_admissible_w_max=bool(
            np.all(gap["covering_ratio"] <= gap["admissible_ratio"] + 1e-12)
        ),
    )


def _check_choice(name: str, value: str, valid) -> None:
    if value not in valid:
        raise ValueError(f"{name} = {value!r}; valid: {', '.join(valid)}")


def _run_scenario(kind: str, params, methods, plants, out_dir: Path, meshcat, progress: bool):
    build = build_arm_joint_diagram if kind == "joint" else build_arm_cartesian_diagram
    label = "arm_joint" if kind == "joint" else "arm_cartesian"
    for method in methods:
        _check_choice("method", method, METHODS)
    for plant in plants:
        _check_choice("plant", plant, PLANTS)
    from tqdm import tqdm

    jobs = [(plant, method) for plant in plants for method in methods]
    runs: dict[str, dict[str, ArmRun]] = {plant: {} for plant in plants}
    # File names carry the disturbance kind: the thesis shows both max (Figs. 2.12-2.17) and
    # velocity-sign (Figs. 2.18-2.32) runs.
    stem = f"{label}_{params.disturbance.kind}"
    result = ArmStudyResult(
        scenario=label,
        disturbance=params.disturbance.kind,
        name=stem,
        params=_params_summary(params),
    )
    for plant, method in tqdm(jobs, desc=label, file=sys.stderr, disable=not progress):
        live = meshcat if plant == "multibody" else None
        diagram, handles = build(params, method, plant, live)
        run = simulate(diagram, handles, params.duration, meshcat=live)
        runs[plant][method] = run
        entry = result.plants.setdefault(plant, PlantEntry())
        entry.table[method] = ViolationRow.from_metrics(violation_metrics(run))
        entry.realtime_factor[method] = run.realtime_factor
        if plant == "multibody":
            if entry.acceleration_gap is None:
                entry.acceleration_gap = {}
            entry.acceleration_gap[method] = _gap_summary(acceleration_gap(run))
            if live is not None:
                replay = save_replay(live, out_dir / f"{stem}_{method}_replay.html")
                if entry.replays is None:
                    entry.replays = {}
                entry.replays[method] = replay
                live.DeleteRecording()
        result.w_max = dict(zip(baxter.ARM_JOINT_NAMES, handles.w_max, strict=True))
        result.injected_w_max = dict(
            zip(baxter.ARM_JOINT_NAMES, handles.injected_w_max, strict=True)
        )
        result.w_max_capped_joints = handles.capped_joints
    figures = []
    for plant, by_method in runs.items():
        if kind == "joint":
            joint = params.target_joint
        else:
            joint = _most_violated_joint(by_method)
            result.plants[plant].plotted_joint = baxter.ARM_JOINT_NAMES[joint]
        title = f"Baxter {label.replace('_', ' ')}, {plant} plant, {params.disturbance.kind} w"
        figures.append(
            plot_joint_time(by_method, joint, out_dir / f"{stem}_{plant}_time.png", title)
        )
        figures.append(
            plot_state_space(by_method, joint, out_dir / f"{stem}_{plant}_state_space.png", title)
        )
        if kind == "cartesian":
            figures.append(plot_cartesian(by_method, out_dir / f"{stem}_{plant}_ee.png", title))
    result.figures = figures
    return result


def _most_violated_joint(by_method: dict[str, ArmRun]) -> int:
    """The joint whose limits the first method (naive, if run) exceeds most, else joint 0."""
    run = next(iter(by_method.values()))
    metrics = violation_metrics(run)
    score = np.maximum(
        metrics["per_joint_max_position_violation"], metrics["per_joint_max_velocity_violation"]
    )
    return int(np.argmax(score)) if score.max() > 0 else 0


def _params_summary(params) -> dict:
    summary = dataclasses.asdict(params)
    if summary.get("q0") is None:
        summary["q0"] = "middle of every joint's range"
    return summary


def run_arm_joint(
    params: ArmJointParams | None = None,
    methods=METHODS,
    plants=PLANTS,
    out_dir: Path = Path("out"),
    meshcat=None,
    progress: bool = True,
) -> ArmStudyResult:
    """Joint-space test on the chosen plants; returns tables, gaps and figure paths."""
    params = params or ArmJointParams()
    return _run_scenario(
        "joint", params, list(methods), list(plants), Path(out_dir), meshcat, progress
    )


def run_arm_cartesian(
    params: ArmCartesianParams | None = None,
    methods=METHODS,
    plants=PLANTS,
    out_dir: Path = Path("out"),
    meshcat=None,
    progress: bool = True,
) -> ArmStudyResult:
    """Cartesian test on the chosen plants; returns tables, gaps and figure paths."""
    params = params or ArmCartesianParams()
    return _run_scenario(
        "cartesian", params, list(methods), list(plants), Path(out_dir), meshcat, progress
    )


def print_tables(result: ArmStudyResult, file=None) -> None:
    file = file or sys.stdout
    for plant, entry in result.plants.items():
        print(format_table(f"{result.name} on the {plant} plant", entry.table), file=file)
        for method, gap in (entry.acceleration_gap or {}).items():
            print(
                f"  {method}: real vs ideal acceleration: max gap {gap.max_instantaneous:.3g} "
                f"rad/s^2 (instantaneous), {gap.max_per_step:.3g} rad/s^2 per step on "
                f"{gap.max_per_step_joint}; relative to a_max, worst on {gap.worst_joint} "
                f"({gap.max_per_step_over_a_max:.2f} a_max); an admissible w_max covers it: "
                f"{'yes' if gap.covered_by_admissible_w_max else 'no'}",
                file=file,
            )
    if result.w_max_capped_joints:
        print(
            f"  w_max capped to the admissible ratio (2.28) on {result.w_max_capped_joints}",
            file=file,
        )
