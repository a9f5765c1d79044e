"""The violation table of the viability studies on the terminal, shared by the single joint
(``joint.py``) and Baxter (``arm.py``); the report's tables are in ``section.py``."""

from __future__ import annotations


def format_table(title: str, rows: dict[str, dict]) -> str:
    """The violation table, one line per method."""
    lines = [
        title,
        f"  {'method':<10} {'max pos viol [rad]':>19} {'max vel viol [rad/s]':>21} "
        f"{'steps in violation':>19}  worst joint",
    ]
    for method, row in rows.items():
        lines.append(
            f"  {method:<10} {row['max_position_violation']:>19.3e} "
            f"{row['max_velocity_violation']:>21.3e} "
            f"{row['steps_in_violation']:>11d} / {row['steps']:<5d}  {row['worst_joint'] or '-'}"
        )
    return "\n".join(lines)
