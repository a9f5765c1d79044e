"""The arm-hand study's report section (``rdex demo``): Baxter carrying the two-finger hand."""

from __future__ import annotations

from pathlib import Path

from robust_dexterity.sims.arm_hand.study import ArmHandParams, ArmHandResult, run_arm_hand
from robust_dexterity.sims.common import output_dir, write_json
from robust_dexterity.sims.report import Section, StageContext, Table, fmt


def arm_hand_stage(ctx: StageContext, params: ArmHandParams, baseline: bool = True) -> Section:
    """Baxter carrying the hand: every run's arm and hand metrics and the fixed-base cost."""
    folder = output_dir(ctx.out, "arm_hand")
    meshcat = ctx.meshcat
    if meshcat is not None:
        meshcat.Delete()
    result = run_arm_hand(
        params,
        folder,
        meshcat,
        baseline=baseline,
        progress=False,
        gain_dir=ctx.out,
    )
    write_json(folder / "arm_hand.json", result)
    return arm_hand_section(result)


def arm_hand_section(result: ArmHandResult) -> Section:
    """The arm-hand section from ``run_arm_hand``'s result."""
    section = Section(
        "Beyond both sources: Baxter carrying the two-finger hand",
        "Baxter's left arm runs a closed wrist path under the task-space viability QP (2.56) "
        "with the robust bounds and a velocity-sign disturbance; the hand, welded to the left "
        "gripper with its plane level, moves the object by the paper's 40 mm / 11 degrees. Hand "
        "controllers: 'scenario' is the paper's object-level state feedback (eqs. 3, 15; "
        "systems/object_controller.py) plus what the moving wrist adds to the hand's dynamics "
        "(systems/mounted_hand.py: gravity in the turning plane and the arm's acceleration a + w, "
        "on the fingers directly and on the object as a wrench its internal-force QP raises the "
        "squeeze against), 'stand_in' an object-level PID through the same torque map "
        "(50 rad/s). Each runs with the arm moving and with the arm still; the difference is "
        "what the object-level model's fixed-base assumption costs (docs/demo.md).",
    )
    if result.scenario_gain is not None:
        section.text += f"\n\nScenario controller gain: {result.scenario_gain}."
    rows = []
    for name, entry in result.runs.items():
        a, h, palm = entry.arm, entry.hand, entry.palm
        rows.append(
            [
                name,
                "completed" if entry.completed else f"stopped: {entry.failure}",
                fmt(a.max_position_violation, 3),
                fmt(a.max_velocity_violation, 3),
                fmt(h.rms_position_error_mm, 3),
                fmt(h.rms_rotation_error_deg, 3),
                fmt(h.max_cone_ratio, 3),
                fmt(h.grasp_kept),
                fmt(h.rotation_tracked),
                fmt(palm.max_in_plane_acceleration, 3),
            ]
        )
    section.tables.append(
        Table(
            [
                "run",
                "status",
                "arm max pos. viol. [rad]",
                "arm max vel. viol. [rad/s]",
                "object RMS error [mm]",
                "object RMS error [deg]",
                "max |f_t| / (mu f_n)",
                "grasp kept",
                "rotation tracked",
                "palm in-plane accel. [m/s^2]",
            ],
            rows,
        )
    )
    for controller, cost in (result.fixed_base_cost or {}).items():
        section.text += (
            f"\n\n{controller}: the moving base costs "
            f"{cost.rms_position_error_increase_mm:+.2f} mm and "
            f"{cost.rms_rotation_error_increase_deg:+.2f} deg of RMS tracking error and "
            f"{cost.max_cone_ratio_increase:+.2f} of friction-cone usage against the "
            "arm-still run."
        )
    section.figures += [Path(f) for f in result.figures]
    if result.replay:
        section.links.append(("Meshcat replay: Baxter carrying the hand", Path(result.replay)))
    return section
