"""The viability studies' report sections (``rdex demo``): the single joint (thesis Sec. 2.4.1)
and Baxter (Sec. 2.4.2), each from its study's params to a
:class:`~robust_dexterity.sims.report.Section`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from robust_dexterity.sims.common import output_dir, write_json
from robust_dexterity.sims.parallel import run_tasks
from robust_dexterity.sims.report import Comparison, Section, StageContext, Table, fmt
from robust_dexterity.sims.viability.arm import ArmCartesianParams, ArmJointParams
from robust_dexterity.sims.viability.arm_study import (
    ArmStudyResult,
    run_arm_cartesian,
    run_arm_joint,
)
from robust_dexterity.sims.viability.joint import JointStudyParams, JointStudyResult, run_study
from robust_dexterity.sims.viability.tables import ViolationRow
from robust_dexterity.synthesis.viability import JointLimits, discrete_time_condition


def _violation_table(title: str, rows: dict[str, ViolationRow]) -> Table:
    return Table(
        ["method", "max position violation [rad]", "max velocity violation [rad/s]", "steps"],
        [
            [
                method,
                fmt(row.max_position_violation, 3),
                fmt(row.max_velocity_violation, 3),
                f"{row.steps_in_violation} / {row.steps}",
            ]
            for method, row in rows.items()
        ],
        title,
    )


def joint_stage(ctx: StageContext, params: JointStudyParams) -> Section:
    """The single joint's violation tables against the thesis' figures."""
    folder = output_dir(ctx.out, "viability_joint")
    result = run_study(params, out_dir=folder, progress=False)
    write_json(folder / "single_joint.json", result)
    return joint_section(result)


def joint_section(result: JointStudyResult) -> Section:
    """The single joint's section from ``run_study``'s result."""
    section = Section(
        "Robust viability: single joint (thesis Sec. 2.4.1, Figs. 2.1, 2.4-2.11)",
        "One joint (q in [-2, 2] rad, v_max 5 rad/s, a_max 10 rad/s^2, dt 0.1 s) always asks for "
        "the largest admissible acceleration toward q_max while a disturbance w_max = a_max / 3 "
        "is added. The thesis shows the naive and the (non-robust) viability bounds violating the "
        "limits under disturbance and the robust bounds keeping them.",
    )
    robust_steps = {}
    for plant, by_kind in result.tables.items():
        for kind, rows in by_kind.items():
            title = f"{plant}, {kind}"
            section.tables.append(_violation_table(title, rows))
            if "robust" in rows:
                robust_steps[title] = rows["robust"].steps_in_violation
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
        Comparison("alpha_1 of example (2.29)", fmt(alpha_1, 3), "0.382"),
        Comparison("alpha_2 of example (2.29)", fmt(alpha_2, 4), "2.618"),
    ]
    section.figures += [Path(f) for f in result.figures]
    section.links += [(f"replay {Path(r).stem}", Path(r)) for r in result.replays]
    return section


def _robust_row(result: ArmStudyResult, plant: str) -> ViolationRow | None:
    entry = result.plants.get(plant)
    return entry.table.get("robust") if entry is not None else None


def arm_stage(
    ctx: StageContext,
    joint: ArmJointParams,
    cartesian: ArmCartesianParams,
    replays: bool = False,
) -> Section:
    """Baxter's joint-space and Cartesian tests on both plants (``replays``: Meshcat replays of
    the multibody runs, ~40 MB each)."""
    folder = output_dir(ctx.out, "viability_arm")
    meshcat = ctx.meshcat if replays else None
    tests = [("arm_joint", joint, folder, meshcat), ("arm_cartesian", cartesian, folder, meshcat)]
    # The two tests on two processes; with replays both draw into this process' Meshcat.
    reports, _ = run_tasks(_arm_test, tests, workers=1 if meshcat is not None else None)
    results = {test[0]: report for test, report in zip(tests, reports, strict=True)}
    for name, result in results.items():
        write_json(folder / f"{name}.json", result)
    return arm_section(results)


def _arm_test(task) -> ArmStudyResult:
    """One of Baxter's tests (top level so that pool workers can run it)."""
    name, params, folder, meshcat = task
    run = run_arm_joint if name == "arm_joint" else run_arm_cartesian
    return run(params, out_dir=folder, meshcat=meshcat, progress=False)


def arm_section(results: dict[str, ArmStudyResult]) -> Section:
    """Baxter's section from the results of ``run_arm_joint`` and ``run_arm_cartesian``."""
    section = Section(
        "Robust viability: Baxter in joint and Cartesian space (thesis Sec. 2.4.2)",
        "Each test on the thesis' ideal acceleration-level plant (where the robust filter must "
        "show zero violations) and on the full Baxter MultibodyPlant driven by inverse-dynamics "
        "torques held over the control period, with the velocity-sign disturbance "
        "(docs/baxter.md).",
    )
    for name, result in results.items():
        for plant, entry in result.plants.items():
            section.tables.append(_violation_table(f"{name}, {plant} plant", entry.table))
            for method, gap in (entry.acceleration_gap or {}).items():
                if method != "robust":
                    continue
                section.text += (
                    f"\n\n{name}, multibody plant, robust: the real acceleration differs from "
                    f"a + w by up to {gap.max_per_step:.3g} rad/s^2 per step "
                    f"({gap.max_per_step_joint}); an admissible w_max covers it: "
                    f"{'yes' if gap.covered_by_admissible_w_max else 'no'}."
                )
            for label, replay in (entry.replays or {}).items():
                section.links.append((f"replay {name} {label}", Path(replay)))
        real = _robust_row(result, "multibody")
        if real is not None:
            section.comparisons.append(
                Comparison(
                    f"{name}, Baxter MultibodyPlant, robust: max position violation [rad]",
                    fmt(real.max_position_violation, 3),
                    "- (the thesis simulates the ideal plant only)",
                    ""
                    if real.steps_in_violation == 0
                    else "the real plant's acceleration differs from a + w (torque held over the "
                    "period, M and the bias change within it): that gap is a disturbance the "
                    "filter was not told about (docs/baxter.md)",
                )
            )
        ideal = _robust_row(result, "ideal")
        if ideal is not None:
            section.comparisons.append(
                Comparison(
                    f"{name}, ideal plant, robust: steps in violation",
                    str(ideal.steps_in_violation),
                    "0 (Figs. 2.18-2.23, 2.26-2.32)",
                    "" if ideal.steps_in_violation == 0 else "see docs/baxter.md",
                )
            )
        section.figures += [Path(f) for f in result.figures]
        if result.w_max_capped_joints:
            section.text += (
                f"\n\n{name}: w_max capped to the admissible ratio of (2.28) on "
                f"{', '.join(result.w_max_capped_joints)} (the thesis states the conditions "
                "verified; at this dt they are not for these joints)."
            )
    return section
