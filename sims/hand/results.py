"""The hand studies' typed results (``scene.py``, ``montecarlo.py``, ... return them; ``section.py``
and ``cli.py`` read them). Their JSON, ``sims.common.to_jsonable``, is the report dicts of before,
key for key and in order; entries keyed by a name that is not an identifier (a motion, a
controller) stay dicts of typed values."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from robust_dexterity.models.hand import HandGeometry
from robust_dexterity.sims.common import OMIT_IF_NONE

_OPTIONAL = {"default": None, "metadata": OMIT_IF_NONE}


@dataclass
class HandMasses:
    links: list[float]  # kg, per link
    object: float  # kg
    object_izz: float  # kg m^2


@dataclass
class GraspPoints:
    """A grasp's planar points in mm, for checking the drawing numerically."""

    finger_1: list[list[float]]  # [base, middle joint, fingertip centre]
    finger_2: list[list[float]]
    object_corners: list[list[float]]


@dataclass
class HandGrasps:
    q_eq: np.ndarray  # rad
    x_o_eq: np.ndarray  # m, m, rad
    q_ic2: np.ndarray
    x_o_ic2: np.ndarray
    mount_tilt_deg: float
    IC1: GraspPoints
    IC2: GraspPoints


@dataclass
class Clearances:
    """Smallest distances along a motion (``scene.hand_clearances``; mm in hand_info, despite the
    ``_m`` of the names, which the JSON keeps)."""

    between_fingers_m: float
    link_to_object_m: float


@dataclass
class Equilibrium:
    J_h: np.ndarray
    M_object_level: np.ndarray
    tau_eq: np.ndarray  # N m
    squeeze_normal_force_N: float
    A: np.ndarray
    B: np.ndarray
    V: np.ndarray
    eig_A_real_imag: list[list[float]]


@dataclass
class UncertaintySets:
    Delta_m: tuple[float, float]
    delta_grid_points: int
    q_box_rad: np.ndarray
    object_y_m: tuple[float, float]
    pose_proposal_box: np.ndarray
    normal_force_N: tuple[float, float]
    xi_acceptance_rate: float
    xi_acceptance_samples: int


@dataclass
class LipschitzEstimate:
    L_A: float
    L_A_tilde: float
    L_B: float
    samples: int
    safety_factor: float


@dataclass
class Lemma1Constants:
    L: float
    L_1_L_2_L_3: tuple[float, float, float]


@dataclass
class HandInfo:
    """:func:`sims.hand.scene.hand_info`'s result."""

    geometry: HandGeometry
    masses_kg: HandMasses
    grasps: HandGrasps
    clearances_mm_along_motions: dict[str, Clearances]  # by motion name
    grasp_map_G0: np.ndarray
    grasp_pinv_G0: np.ndarray
    grasp_null_space_G0: np.ndarray
    at_equilibrium: Equilibrium
    sets: UncertaintySets
    lipschitz: dict[str, LipschitzEstimate]  # by units: "paper", "SI"
    lemma1_paper_units_mu1_theta30: Lemma1Constants
    paper_L_xi: tuple[float, float, float]


# --- montecarlo.py ---------------------------------------------------------------------------


@dataclass
class MonteCarloRun:
    """One simulation of the campaign (``montecarlo.run_case``); the metrics are None where the
    run failed before producing them."""

    index: int
    controller: str
    ic: int
    delta_mm: float
    initial_pose: list[float]  # m, m, rad
    completed: bool
    failure: str | None
    success: bool
    grasp_kept: bool
    rms_position_error_mm: float | None
    rms_angle_error_deg: float | None
    final_position_error_mm: float | None
    max_cone_ratio: float | None
    slip_mm: float | None


@dataclass
class RmsStatistics:
    """The RMS position error (mm) over the completed runs with a finite value."""

    mean: float
    p5: float
    median: float
    p95: float
    max: float
    runs_with_a_value: int


@dataclass
class Rates:
    runs: int
    success_rate: float
    success_ci99: tuple[float, float]  # Clopper-Pearson
    grasp_kept_rate: float
    grasp_kept_ci99: tuple[float, float]
    rms_position_error_mm: RmsStatistics | None  # None (JSON null): no run with a value


@dataclass
class ControllerSummary(Rates):
    by_ic: dict[str, Rates] = field(default_factory=dict)  # "IC1", "IC2"


@dataclass
class Ic2Statement:
    """The paper's "C^Delta loses stability at IC2", judged on the campaign."""

    controller: str
    ic2_runs: int
    ic2_grasp_lost: int
    ic2_grasp_lost_rate: float
    ic2_grasp_lost_ci99: tuple[float, float]
    verdict: str  # "reproduced", "refuted" or "inconclusive"


@dataclass
class Ic2NotRun:
    """The IC2 statement when its controller is not in the campaign."""

    verdict: str  # "not run"
    controller: str


@dataclass
class MonteCarloResult:
    """:func:`sims.hand.montecarlo.run_monte_carlo`'s result."""

    runs: int
    seed: int
    duration_s: float
    controllers: list[str]
    backend: str  # "serial", "process_pool" or "dask"
    workers: int | None = field(**_OPTIONAL)  # serial and process pool
    scheduler: str | None = field(**_OPTIONAL)  # Dask
    summary: dict[str, ControllerSummary] = field(default_factory=dict)  # by controller
    ic2_statement: Ic2Statement | Ic2NotRun | None = None
    rows: list[MonteCarloRun] = field(default_factory=list)  # in case order
    figure: str | None = field(**_OPTIONAL)  # the command's figure (figures.montecarlo_figure)


# --- figures.py ------------------------------------------------------------------------------


@dataclass
class ControllerFigureMetrics:
    """One controller's closed-loop runs of Figs. 2-6: the largest real part of the loop's poles
    along each trajectory (1/s; None without poles), under the paper's design model and the
    implemented law, and the run's metrics (``closed_loop.run_closed_loop``)."""

    ic1_design_max_pole_real: float | None
    ic1_implemented_max_pole_real: float | None
    ic1: dict
    ic2_design_max_pole_real: float | None
    ic2_implemented_max_pole_real: float | None
    ic2: dict

    def by_ic(self) -> dict[str, dict]:
        return {"ic1": self.ic1, "ic2": self.ic2}


@dataclass
class FiguresResult:
    """:func:`sims.hand.figures.run_figures`'s result (also ``closed_loop_metrics.json``)."""

    figures: dict[str, Path]  # "fig2" ... "fig6"
    metrics: dict[str, ControllerFigureMetrics]  # by controller
    skipped_controllers: dict[str, str]  # controller -> why its gain is missing
    strobe_controller: str | None  # the controller of Fig. 4 (None: no IC2 run)


# --- faults.py -------------------------------------------------------------------------------


@dataclass
class FaultRun:
    """One run of the fault campaign (``faults.run_fault_task``); the metrics are None where the
    run failed before producing them."""

    fault: str  # "none" or a fault of faults.FAULTS
    level: float  # the fault's level, in its unit (faults.UNITS)
    index: int  # the Monte Carlo case
    completed: bool
    failure: str | None
    success: bool
    grasp_kept: bool
    rms_position_error_mm: float | None
    slip_mm: float | None


@dataclass
class FaultSummary:
    runs: int
    levels: list[float]
    success_rate: float
    success_interval: tuple[float, float]  # Clopper-Pearson at faults.CONFIDENCE
    grasp_kept_rate: float
    grasp_kept_interval: tuple[float, float]


@dataclass
class FirstFailure:
    """A fault's first failure point, by bisection over its severity on the nominal case."""

    fault: str  # a key of faults.SEVERITY
    first_failure: float | None  # None: no failure over the searched range
    last_success: float | None  # None: fails without the fault
    evaluations: int  # closed-loop runs
    note: str


@dataclass
class CampaignLevels:
    noise: float  # rad
    delay: int  # ticks
    saturation: float  # N m
    friction: float  # true / designed
    contact: list[float]  # m, both edges of Delta


@dataclass
class FaultsResult:
    """:func:`sims.hand.faults.run_faults`'s result (``controller``: set by the command)."""

    runs: int
    seed: int
    duration_s: float
    nominal_peak_torque_Nm: float
    bisections: int
    campaign_levels: CampaignLevels
    confidence: float
    backend: str  # "serial", "process_pool" or "dask"
    workers: int | None = field(**_OPTIONAL)
    scheduler: str | None = field(**_OPTIONAL)
    summary: dict[str, FaultSummary] = field(default_factory=dict)  # by fault, "none" first
    first_failure: list[FirstFailure] = field(default_factory=list)
    rows: list[FaultRun] = field(default_factory=list)
    controller: dict | None = field(**_OPTIONAL)  # the gain's source (gains.controller_gain)


# --- synth_cli.py ----------------------------------------------------------------------------


@dataclass
class SynthReport:
    """``rdex synth``'s report (``synth_report.json``, and stdout with --json). The per-controller
    entries are the gain files' metadata (``synthesis.controllers``, plus wall_time_s, gain and
    file) or ``{"error": ...}`` for a failed synthesis; the sample sizes and validation rows are
    ``required_samples``' and ``validate_gains``' dicts (without the poles)."""

    controllers: dict[str, dict]
    config: dict  # SynthesisConfig.as_dict()
    sample_sizes: dict[str, dict]  # feas / opt: N of Theorem 1 / 2
    validation_export: Path | None = field(**_OPTIONAL)  # with --export-validation
    validation: list[dict] | None = field(**_OPTIONAL)  # with --validate N
    validation_figure: Path | None = field(**_OPTIONAL)
    # Not in the written file (it is the file's own path): set after writing, printed with --json.
    report_file: Path | None = field(**_OPTIONAL)
