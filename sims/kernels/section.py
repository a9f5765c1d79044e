"""The kernel studies' report section (``rdex demo``, thesis chapter 3)."""

from __future__ import annotations

from pathlib import Path

from robust_dexterity.sims.common import output_dir, write_json
from robust_dexterity.sims.kernels.params import KernelParams
from robust_dexterity.sims.kernels.results import (
    DoublePendulumResult,
    GilbertTanResult,
    PendulumResult,
    scalar_entries,
)
from robust_dexterity.sims.kernels.study import (
    double_pendulum_report,
    gilbert_tan_report,
    pendulum_report,
)
from robust_dexterity.sims.parallel import run_tasks
from robust_dexterity.sims.report import Comparison, Section, StageContext, Table, fmt


def kernels_stage(ctx: StageContext, p: KernelParams) -> Section:
    """The pendulum kernels against the thesis' numbers, Gilbert-Tan and the double pendulum,
    each report a task on ``p.workers`` processes (they are independent)."""
    folder = output_dir(ctx.out, "kernels")
    tasks = [(f"pendulum_l{length:g}", length, p.methods, folder) for length in p.lengths]
    if p.gilbert_tan:
        tasks.append(("gilbert_tan", None, None, folder))
    if p.double_pendulum:
        tasks.append(("double_pendulum", None, None, folder))
    # The longest report first, so that it does not trail the others on the pool.
    scheduled = sorted(tasks, key=lambda task: task[0] != "double_pendulum")
    reports, _ = run_tasks(_report, scheduled, workers=p.workers)
    by_name = {task[0]: report for task, report in zip(scheduled, reports, strict=True)}
    results = {task[0]: by_name[task[0]] for task in tasks}
    write_json(folder / "kernels.json", results)
    return kernels_section(results, folder)


def _report(task):
    """One report of the stage (top level so that pool workers can run it)."""
    name, length, methods, folder = task
    if name == "gilbert_tan":
        return gilbert_tan_report(folder)
    if name == "double_pendulum":
        return double_pendulum_report(folder)
    return pendulum_report(length, methods, None, folder)


def kernels_section(
    results: dict[str, PendulumResult | GilbertTanResult | DoublePendulumResult], folder: Path
) -> Section:
    """The kernels' section from the reports of ``study.py`` (``folder``: their figures)."""
    section = Section(
        "Viability kernels under torque limits (thesis chapter 3)",
        "The torque-limited pendulum of Sec. 3.3.3-3.4 (m = 1.5 kg, |tau| <= 15 N m, q in "
        "[0, 0.5] rad, v in [0, 2] rad/s), at the printed length l = 1.5 m and at l = 2.0 m, the "
        "length that reproduces the thesis' 'ground truth' 1.92 rad/s (docs/kernels.md).",
    )
    rows = []
    for report in results.values():
        if not isinstance(report, PendulumResult):
            continue
        length = report.length_m
        exact = report.exact.v_max_viable_at_q0
        section.comparisons.append(
            Comparison(
                f"largest viable velocity at q = 0, exact, l = {length:g} m",
                fmt(exact),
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
        for run in report.bravo or []:
            fraction = run.threshold_fraction
            if run.thesis_boxes is not None:
                section.comparisons.append(
                    Comparison(
                        f"extended Bravo box count, threshold 1/{round(1 / fraction)}, l = {length:g} m",
                        str(run.boxes),
                        str(run.thesis_boxes),
                        "the thesis' list management (Alg. 8 discards a kept box with its areas, "
                        "Alg. 9 re-analyzes whole strips) is not recoverable from the text and "
                        "ours refines more, so we keep more, more accurate boxes (docs/kernels.md)"
                        if run.boxes != run.thesis_boxes
                        else "",
                    )
                )
            if run.thesis_v_at_q0 is not None:
                section.comparisons.append(
                    Comparison(
                        f"extended Bravo v at q = 0, threshold 1/{round(1 / fraction)}, l = {length:g} m",
                        fmt(run.v_at_q0_approx),
                        fmt(run.thesis_v_at_q0),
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
                    str(run.boxes),
                    fmt(run.v_at_q0_approx),
                    fmt(run.gap_at_q0_percent, 3),
                    fmt(run.seconds, 3),
                ]
            )
            if run.figure:
                section.figures.append(Path(run.figure))
        certified = report.certified
        if certified:
            rows.append(
                [
                    f"l = {length:g}, certified ({certified.cells} cells)",
                    str(certified.boxes),
                    fmt(certified.v_at_q0_approx),
                    fmt(certified.worst_gap_percent, 3),
                    fmt(certified.seconds, 3),
                ]
            )
            if certified.figure:
                section.figures.append(Path(certified.figure))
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
            flat = scalar_entries(report)
            section.tables.append(
                Table(["quantity", "value"], [[k, fmt(v)] for k, v in flat.items()], name)
            )
            if report.figure is not None:
                section.figures.append(Path(report.figure))
    already = set(section.figures)
    section.figures += [f for f in sorted(folder.glob("*.png")) if f not in already]
    return section
