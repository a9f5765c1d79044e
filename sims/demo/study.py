"""``rdex demo``: both methods end to end, one report. The demo only orchestrates.

Each stage is a study's ``section.py`` function ``(StageContext, the study's params) -> Section``;
this module holds the stage table, the loop and the failure capture, nothing about any study:

1. ``synthesis``: the scenario-LMI controllers of paper Sec. IV-A, gains cached under
   ``out/gains`` (``sims/hand/section.py``).
2. ``hand_model``: the hand's geometry, linearization and Lipschitz constants against the paper,
   its figure and a Meshcat replay of the grasps (``sims/hand/section.py``).
3. ``hand_closed_loop``: the paper's closed-loop simulations, Figs. 2-6 (``sims/hand/section.py``).
3b. ``hand_campaigns``: a small live Monte Carlo and faults campaign beside the recorded
   full-size ones (``sims/hand/section.py``).
4. ``viability_joint``: the single joint of thesis Sec. 2.4.1 (``sims/viability/section.py``).
5. ``viability_arm``: Baxter in joint and Cartesian space on the ideal and the multibody plant
   (``sims/viability/section.py``).
6. ``kernels``: viability kernels under torque limits, thesis chapter 3
   (``sims/kernels/section.py``).
7. ``arm_hand``: Baxter carrying the hand, with its Meshcat replay (``sims/arm_hand/section.py``).

A stage that raises is reported with its error in the report and makes the exit status non-zero.
All parameters come from :class:`DemoConfig`, which nests each study's params (embedded defaults
= ``sims/demo/configs/demo.yaml``); ``--config FILE.yaml`` and ``--set`` override any subset.
"""

from __future__ import annotations

import dataclasses
import gc
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from robust_dexterity.sims.arm_hand import section as arm_hand_section
from robust_dexterity.sims.arm_hand.study import ArmHandParams
from robust_dexterity.sims.common import output_dir, write_json
from robust_dexterity.sims.config import load_typed
from robust_dexterity.sims.hand import section as hand_section
from robust_dexterity.sims.hand.params import (
    CampaignsParams,
    ClosedLoopParams,
    HandModelParams,
)
from robust_dexterity.sims.kernels import section as kernels_section
from robust_dexterity.sims.kernels.params import KernelParams
from robust_dexterity.sims.report import Section, StageContext, Table, write_report
from robust_dexterity.sims.viability import section as viability_section
from robust_dexterity.sims.viability.arm import ArmCartesianParams, ArmJointParams
from robust_dexterity.sims.viability.joint import JointStudyParams

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
DEFAULT_CONFIG_FILE = CONFIG_DIR / "demo.yaml"
STAGES = (
    "synthesis",
    "hand_model",
    "hand_closed_loop",
    "hand_campaigns",
    "viability_joint",
    "viability_arm",
    "kernels",
    "arm_hand",
)


# ------------------------------------------------------------------------------------------------
# Configuration
# ------------------------------------------------------------------------------------------------


@dataclass
class DemoConfig:
    """Every parameter of ``rdex demo``; the defaults are the sources' settings."""

    stages: list[str] = field(default_factory=lambda: list(STAGES))
    single_joint: JointStudyParams = field(default_factory=JointStudyParams)
    arm_joint: ArmJointParams = field(default_factory=ArmJointParams)
    arm_cartesian: ArmCartesianParams = field(default_factory=ArmCartesianParams)
    hand_model: HandModelParams = field(default_factory=HandModelParams)
    kernels: KernelParams = field(default_factory=KernelParams)
    arm_hand: ArmHandParams = field(default_factory=ArmHandParams)
    closed_loop: ClosedLoopParams = field(default_factory=ClosedLoopParams)
    campaigns: CampaignsParams = field(default_factory=CampaignsParams)
    # The arm-hand runs with the arm still (the fixed-base baseline), next to the moving ones.
    arm_hand_baseline: bool = True
    # Scenarios of C^Xi_feas and C^Xi_opt; None: the N that Theorems 1 and 2 ask for. A smaller
    # N is a truncated run, recorded as such in the gain files.
    synthesis_samples: int | None = None
    # Replays of the Baxter viability runs (three methods x two tests, ~40 MB each): off by default.
    viability_replays: bool = False

    def __post_init__(self) -> None:
        unknown = [s for s in self.stages if s not in STAGES]
        if unknown:
            raise ValueError(f"stages {unknown} are unknown; valid: {', '.join(STAGES)}")


def quick_config(config: DemoConfig) -> DemoConfig:
    """Shorter simulations and smaller samples (``--quick``, for tests): same stages."""
    c = dataclasses.replace(config)
    c.single_joint = dataclasses.replace(config.single_joint, steps=20)
    c.arm_joint = dataclasses.replace(config.arm_joint, duration=0.3)
    c.arm_cartesian = dataclasses.replace(config.arm_cartesian, duration=0.2)
    c.hand_model = dataclasses.replace(
        config.hand_model, lipschitz_samples=100, acceptance_samples=1000
    )
    c.kernels = dataclasses.replace(
        config.kernels, lengths=[1.5], methods="certified", gilbert_tan=False, double_pendulum=False
    )
    c.arm_hand = dataclasses.replace(config.arm_hand, duration=0.4)
    c.closed_loop = dataclasses.replace(config.closed_loop, duration=1.0, controllers=["nominal"])
    c.campaigns = dataclasses.replace(
        config.campaigns,
        montecarlo=dataclasses.replace(
            config.campaigns.montecarlo, runs=1, duration=1.0, controllers=["nominal"]
        ),
        faults=dataclasses.replace(
            config.campaigns.faults, runs=1, duration=1.0, controller="nominal", bisect=False
        ),
    )
    c.synthesis_samples = 200
    c.arm_hand_baseline = False
    return c


def load_config(path: Path | None) -> DemoConfig:

    if path is None:
        return DemoConfig()
    return load_typed(Path(path), DemoConfig)


# ------------------------------------------------------------------------------------------------
# Stages
# ------------------------------------------------------------------------------------------------


STAGE_FUNCTIONS: dict[str, Callable[[StageContext, DemoConfig], Section]] = {
    "synthesis": lambda ctx, c: hand_section.synthesis_stage(ctx, c.synthesis_samples),
    "hand_model": lambda ctx, c: hand_section.hand_model_stage(ctx, c.hand_model),
    "hand_closed_loop": lambda ctx, c: hand_section.closed_loop_stage(ctx, c.closed_loop),
    "hand_campaigns": lambda ctx, c: hand_section.campaigns_stage(ctx, c.campaigns),
    "viability_joint": lambda ctx, c: viability_section.joint_stage(ctx, c.single_joint),
    "viability_arm": lambda ctx, c: viability_section.arm_stage(
        ctx, c.arm_joint, c.arm_cartesian, c.viability_replays
    ),
    "kernels": lambda ctx, c: kernels_section.kernels_stage(ctx, c.kernels),
    "arm_hand": lambda ctx, c: arm_hand_section.arm_hand_stage(
        ctx, c.arm_hand, c.arm_hand_baseline
    ),
}


# ------------------------------------------------------------------------------------------------
# Orchestration
# ------------------------------------------------------------------------------------------------


@dataclass
class StageOutcome:
    name: str
    status: str  # "ok" | "not available" | "failed"
    seconds: float
    message: str = ""


@dataclass
class DemoResult:
    report: Path
    outcomes: list[StageOutcome]
    seconds: float

    @property
    def failed(self) -> list[str]:
        return [o.name for o in self.outcomes if o.status == "failed"]

    @property
    def exit_status(self) -> int:
        return 1 if self.failed else 0


def run_demo(
    out: Path,
    config: DemoConfig | None = None,
    *,
    quick: bool = False,
    meshcat=None,
    progress: bool = True,
) -> DemoResult:
    """Runs every configured stage, writes ``out/report.html`` and ``out/demo.json``."""
    from tqdm import tqdm

    config = config or DemoConfig()
    if quick:
        config = quick_config(config)
    out = output_dir(out)
    ctx = StageContext(out=out, quick=quick, meshcat=meshcat)
    sections: list[Section] = []
    outcomes: list[StageOutcome] = []
    start = time.perf_counter()
    bar = tqdm(config.stages, desc="rdex demo", file=sys.stderr, disable=not progress)
    for name in bar:
        bar.set_postfix_str(name)
        t0 = time.perf_counter()
        try:
            section = STAGE_FUNCTIONS[name](ctx, config)
            outcome = StageOutcome(name, "ok", time.perf_counter() - t0)
        except Exception as err:  # a failing stage is reported, and fails the exit status
            outcome = StageOutcome(
                name, "failed", time.perf_counter() - t0, f"{type(err).__name__}: {err}"
            )
            section = Section(
                f"{name}: FAILED",
                f"The stage raised {type(err).__name__}: {err}\n\n"
                + traceback.format_exc(limit=-3).replace(f"{Path.cwd()}/", "")[-3000:],
            )
            print(f"rdex demo: stage {name} failed: {err}", file=sys.stderr)
        section.text = (section.text + f"\n\nstage time: {outcome.seconds:.1f} s").strip()
        sections.append(section)
        outcomes.append(outcome)
        # A stage's diagrams, plants and figures hold reference cycles: free them before the
        # next stage builds its own, so the stages' peaks do not stack up.
        gc.collect()
    total = time.perf_counter() - start
    summary = Section(
        "Stages",
        tables=[
            Table(
                ["stage", "status", "time [s]", "note"],
                [[o.name, o.status, f"{o.seconds:.1f}", o.message] for o in outcomes],
                f"total {total:.0f} s{' (--quick: shortened simulations)' if quick else ''}",
            )
        ],
    )
    report = write_report(
        out / "report.html",
        "robust-dexterity: scenario-LMI in-hand manipulation and robust viability",
        [summary, *sections],
        intro=(
            "Every figure of every stage, with our numbers beside the sources' (the scenario-LMI "
            "in-hand manipulation paper and the robust viability thesis) and a sentence for each "
            "discrepancy. Replays are self-contained Meshcat HTML files (no network needed)."
        ),
    )
    write_json(
        out / "demo.json",
        {
            "quick": quick,
            "seconds": total,
            "stages": [dataclasses.asdict(o) for o in outcomes],
            "report": report,
        },
    )
    return DemoResult(report, outcomes, total)
