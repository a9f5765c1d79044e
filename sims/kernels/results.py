"""The kernel studies' typed results (``study.py`` returns them, ``section.py`` reads them). Their
JSON, ``sims.common.to_jsonable``, is the report dicts of before, key for key and in order; an
optional entry (a method not run, a figure without an output folder) is left out while None."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from robust_dexterity.sims.common import OMIT_IF_NONE

_OPTIONAL = {"default": None, "metadata": OMIT_IF_NONE}


@dataclass
class ExactKernel:
    v_max_viable_at_q0: float  # rad/s
    braking_boundary_at_q0_uncapped: float
    closed_form_v_at_q0: float
    integration_vs_closed_form_max_error: float
    seconds: float


@dataclass
class BravoRun:
    threshold_fraction: float
    boxes: int
    thesis_boxes: int | None
    v_at_q0_exact: float
    v_at_q0_approx: float
    gap_at_q0_percent: float
    thesis_v_at_q0: float | None
    inside_exact: bool
    seconds: float
    figure: Path | None = field(**_OPTIONAL)


@dataclass
class CertifiedRun:
    cells: int
    v_at_q0_exact: float
    v_at_q0_approx: float
    gap_at_q0_percent: float
    worst_gap_percent: float
    inside_exact: bool
    seconds: float
    mpmath_verified: bool
    boxes: int
    figure: Path | None = field(**_OPTIONAL)


@dataclass
class InvariantFilterRun:
    dt_s: float
    torque_disturbance_Nm: float
    accel_down_range: list[float]
    accel_up_range: list[float]
    w_max: float
    discrete_time_condition: bool
    v_at_q0: float
    gap_at_q0_percent: float
    worst_gap_percent: float
    simulation_max_limit_violation: float
    simulation_left_set: bool
    simulation_saturation_acted: bool


@dataclass
class PendulumResult:
    """:func:`pendulum_report`'s result."""

    length_m: float
    mass_kg: float
    torque_limit_Nm: float
    q_range_rad: list[float]
    v_range_rad_s: list[float]
    exact: ExactKernel
    bravo: list[BravoRun] | None = field(**_OPTIONAL)
    certified: CertifiedRun | None = field(**_OPTIONAL)
    invariant_filter: dict[str, InvariantFilterRun] | None = field(**_OPTIONAL)
    # The summary the terminal and the report read (from the certified run, else the last
    # Bravo run, else the exact kernel).
    v_max_viable_at_q0_exact: float = 0.0
    v_max_viable_at_q0_approx: float = 0.0
    worst_gap_percent: float = 0.0
    box_count: int = 0
    seconds: float = 0.0


@dataclass
class CertifiedSetSummary:
    # per joint, the smallest and largest certified authority over the cells
    accel_down_min: np.ndarray
    accel_down_max: np.ndarray
    accel_up_min: np.ndarray
    accel_up_max: np.ndarray
    w_max: np.ndarray
    cells: int
    discrete_time_condition: bool
    seconds: float
    grid_states_inside: int
    share_of_viable_percent: float


@dataclass
class BruteForce:
    grid_points_per_dim: int
    grid_states: int
    viable_by_braking: int
    seconds: float


@dataclass
class SimulationSummary:
    runs: int
    duration_s: float
    max_limit_violation: float
    left_certified_set: bool
    saturation_acted: bool
    peak_torque_fraction: float


@dataclass
class DoublePendulumResult:
    """:func:`double_pendulum_report`'s result."""

    state_box: dict[str, float]
    dt_s: float
    torque_disturbance_Nm: float
    effort_limits_Nm: np.ndarray
    certified: dict[str, CertifiedSetSummary]
    brute_force: BruteForce
    grid_states_in_certified_set: int
    grid_states_viable_union: int
    certified_share_of_viable_percent: float
    certified_not_found_by_braking: int
    simulations: SimulationSummary
    # The summary keys, as for the pendulum (velocity at q = 0 of joint 1, others at rest; the
    # "exact" value is the brute-force grid's, an inner estimate).
    v_max_viable_at_q0_approx: float
    v_max_viable_at_q0_exact: float
    worst_gap_percent: float
    box_count: int
    seconds: float
    figure: Path | None = field(**_OPTIONAL)


@dataclass
class GilbertTanResult:
    """:func:`gilbert_tan_report`'s result."""

    limits_q_v_a: list[float]
    dt_s: float
    horizon_t_star: int
    linear_programs: int
    seconds: float
    closed_form_seconds: float
    # positions are constrained at the samples only, so the discrete set may exceed the
    # continuous-time kernel slightly; both signs are reported
    max_relative_shortfall_vs_continuous_kernel_percent: float
    max_relative_excess_vs_continuous_kernel_percent: float
    figure: Path | None = field(**_OPTIONAL)


def scalar_entries(result) -> dict:
    """The scalar entries (numbers, strings, booleans) of a result, in order: the report's
    quantity tables."""
    values = {f.name: getattr(result, f.name) for f in dataclasses.fields(result)}
    return {k: v for k, v in values.items() if isinstance(v, int | float | str | bool)}
