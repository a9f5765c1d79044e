"""What the viability studies' results share: the violation row of a table
(:class:`ViolationRow`) and its terminal table, for the single joint (``joint.py``) and Baxter
(``arm_study.py``); the report's tables are in ``section.py``."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class ViolationRow:
    """One method's line of a violation table (``synthesis.viability.violation_summary``)."""

    max_position_violation: float  # rad, at any instant
    max_velocity_violation: float  # rad/s
    steps_in_violation: int
    steps: int
    worst_joint: str | None  # None: no violation, or a single joint

    @classmethod
    def from_metrics(cls, metrics: dict) -> ViolationRow:
        return cls(**{name: metrics[name] for name in cls.__dataclass_fields__})


def format_table(title: str, rows: dict[str, ViolationRow]) -> str:
    """The violation table, one line per method."""
    lines = [
        title,
        f"  {'method':<10} {'max pos viol [rad]':>19} {'max vel viol [rad/s]':>21} "
        f"{'steps in violation':>19}  worst joint",
    ]
    for method, row in rows.items():
        lines.append(
            f"  {method:<10} {row.max_position_violation:>19.3e} "
            f"{row.max_velocity_violation:>21.3e} "
            f"{row.steps_in_violation:>11d} / {row.steps:<5d}  {row.worst_joint or '-'}"
        )
    return "\n".join(lines)
