"""The parameters of the hand commands (``rdex hand ...``, ``rdex synth``), each a validated
dataclass that ``--config FILE.yaml`` and ``--set`` are read against. Units are the flags' units
(``delta`` in mm as ``--delta``), so a message names what the user typed."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from robust_dexterity.models.checks import check_count, check_positive, check_range
from robust_dexterity.sims.hand.faults import FaultsParams
from robust_dexterity.sims.hand.gains import GAIN_SOURCES
from robust_dexterity.synthesis.controllers import CONTROLLERS, SynthesisConfig
from robust_dexterity.synthesis.dregion import SOLVER_NAMES, DRegion
from robust_dexterity.synthesis.grasp import DELTA_RANGE
from robust_dexterity.synthesis.hand_dynamics import DESIGN_MODELS
from robust_dexterity.synthesis.scenarios import DEFAULT_DESIGN_MODEL

DELTA_RANGE_MM = tuple(1e3 * d for d in DELTA_RANGE)  # (-4, 5) mm, Sec. IV-B


def _check_controllers(name: str, controllers, valid=GAIN_SOURCES) -> None:
    bad = [c for c in controllers if c not in valid]
    if bad or not controllers:
        raise ValueError(f"{name} = {list(controllers)}; give one or more of {', '.join(valid)}")


@dataclass
class RegionOverride:
    """The synthesis' D-region disk and normalisation, when a command changes them (None: the
    paper's, Sec. IV-C)."""

    r: float | None = None  # D-region disk radius (paper: 7)
    mu: float | None = None  # normalisation bound mu of (27) (1)
    alpha: float | None = None  # D-region decay rate (paper: 0.5)
    design_model: str | None = None  # implemented (law (3), default) | paper (torques held)

    def synthesis(self) -> SynthesisConfig | None:
        """The synthesis configuration, or None for the paper's."""
        if self.r is None and self.mu is None and self.alpha is None and self.design_model is None:
            return None
        config = SynthesisConfig()
        if self.design_model is not None:
            if self.design_model not in DESIGN_MODELS:
                raise ValueError(
                    f"design_model = {self.design_model!r}; valid: {', '.join(DESIGN_MODELS)}"
                )
            config = dataclasses.replace(config, design_model=self.design_model)
        if self.alpha is not None:
            config = dataclasses.replace(
                config, region=dataclasses.replace(config.region, alpha=self.alpha)
            )
        if self.r is not None:
            config = dataclasses.replace(
                config, region=dataclasses.replace(config.region, r=self.r)
            )
        if self.mu is not None:
            config = dataclasses.replace(config, mu=self.mu)
        return config

    def __post_init__(self) -> None:
        self.synthesis()  # validates r (against alpha) and mu


@dataclass
class HandModelParams:
    """The hand-model stage of ``rdex demo``: the numbers of ``rdex hand info`` and the replay."""

    lipschitz_samples: int = 2000  # Xi samples for L_A, L_B (sims.hand.scene.hand_info)
    acceptance_samples: int = 20000  # samples of the Xi acceptance rate
    seed: int = 0
    replay: bool = True  # the grasps (IC1 -> IC2) as a Meshcat replay

    def __post_init__(self) -> None:
        check_count("lipschitz_samples", self.lipschitz_samples)
        check_count("acceptance_samples", self.acceptance_samples)
        check_count("seed", self.seed, minimum=0)


@dataclass
class ClosedLoopParams:
    """The closed-loop stage of ``rdex demo``: the paper's Figs. 2-6."""

    duration: float = 6.0  # s, the paper's Figs. 2-3
    controllers: list[str] = field(default_factory=lambda: ["delta", "feas", "opt"])

    def __post_init__(self) -> None:
        check_positive("duration", self.duration, "s")
        _check_controllers("controllers", self.controllers)


@dataclass
class HandInfoParams:
    """``rdex hand info``: the model's numbers."""

    lipschitz_samples: int = 2000  # Xi samples for L_A, L_B
    acceptance_samples: int = 20000  # samples of the Xi acceptance rate
    seed: int = 0  # sampler seed

    def __post_init__(self) -> None:
        check_count("lipschitz_samples", self.lipschitz_samples)
        check_count("acceptance_samples", self.acceptance_samples)
        check_count("seed", self.seed, minimum=0)


@dataclass
class HandShowParams:
    """``rdex hand show``: the hand at IC1 -> IC2 (a figure, and a replay with --meshcat)."""


@dataclass
class HandSimParams:
    """``rdex hand sim``: one closed-loop contact simulation (paper Sec. IV-D)."""

    ic: int = 1  # initial condition: 1 or 2
    controller: str = "feas"  # delta | feas | opt | nominal
    delta: float = 0.0  # mm, true contact-2 offset, in [-4, 5] (the controller assumes 0)
    duration: float = 6.0  # s
    synthesis: RegionOverride = field(default_factory=RegionOverride)

    def __post_init__(self) -> None:
        if self.ic not in (1, 2):
            raise ValueError(f"ic = {self.ic!r}; valid initial conditions: 1, 2 (Sec. IV-D)")
        _check_controllers("controller", [self.controller])
        check_range("delta", self.delta, *DELTA_RANGE_MM, "mm")
        check_positive("duration", self.duration, "s")


@dataclass
class HandFiguresParams:
    """``rdex hand figures``: Figs. 2-6 for each controller whose gain is available."""

    duration: float = 6.0  # s
    # Figs. 2-6's controllers; feas_max_decay (a bisection over alpha, cached once solved) is opt-in.
    controllers: list[str] = field(default_factory=lambda: ["delta", "feas", "opt", "nominal"])
    synthesis: RegionOverride = field(default_factory=RegionOverride)
    workers: int | None = None  # processes for the runs and their poles (None: one per core)

    def __post_init__(self) -> None:
        check_positive("duration", self.duration, "s")
        _check_controllers("controllers", self.controllers)
        if self.workers is not None:
            check_count("workers", self.workers)


@dataclass
class MonteCarloParams:
    """``rdex hand montecarlo``: draws of (delta, x_o0), success rates per controller."""

    runs: int = 20  # draws of (delta, x_o0)
    workers: int | None = None  # processes (None: one per core)
    scheduler: str | None = None  # Dask scheduler address (tcp://host:8786)
    seed: int = 0  # campaign seed
    duration: float = 4.0  # s, each run
    controllers: list[str] = field(default_factory=lambda: ["delta", "feas"])
    synthesis: RegionOverride = field(default_factory=RegionOverride)

    def __post_init__(self) -> None:
        check_count("runs", self.runs)
        if self.workers is not None:
            check_count("workers", self.workers)
        check_count("seed", self.seed, minimum=0)
        check_positive("duration", self.duration, "s")
        _check_controllers("controllers", self.controllers)
        if self.scheduler is not None and "://" not in self.scheduler:
            raise ValueError(
                f"scheduler = {self.scheduler!r} is not an address like tcp://host:8786"
            )


def _demo_montecarlo() -> MonteCarloParams:
    return MonteCarloParams(runs=4, controllers=["delta", "feas", "nominal", "feas_max_decay"])


def _demo_faults() -> FaultsParams:
    return FaultsParams(runs=2, bisect=False)  # the recorded campaign has the bisections


@dataclass
class CampaignsParams:
    """``rdex demo``'s campaigns stage: a small live Monte Carlo and faults campaign (the pipeline
    runs end to end), shown beside the recorded full-size campaigns (``sims/hand/recorded``)."""

    montecarlo: MonteCarloParams = field(default_factory=_demo_montecarlo)
    faults: FaultsParams = field(default_factory=_demo_faults)
    recorded: bool = True  # also show the recorded full-size campaigns


@dataclass
class SynthParams:
    """``rdex synth``: the scenario-LMI synthesis (paper Sec. III, IV-A/C)."""

    controller: str = "all"  # delta | feas | opt | all
    epsilon: float = 0.5  # Theorem 1 level
    beta: float = 1e-3  # Theorem 1 confidence
    samples: int | None = None  # overrides N for feas/opt (a truncated run)
    solver: str = "clarabel"
    alpha: float = 0.5  # decay rate of the D-region
    theta: float = 30.0  # deg, sector half-angle
    r: float = 7.0  # disk radius of the D-region
    mu: float = 1.0  # normalisation bound mu of (27)
    seed: int = 0  # sampling seed of the Xi scenarios
    validate: int = 0  # fresh Xi samples to validate on (0: skip)
    design_model: str = DEFAULT_DESIGN_MODEL  # implemented: law (3) as the loop runs it | paper
    # With validate > 0: write A (N,6,6), B (N,6,3), L_c (3,6) per controller, alpha, r, theta_deg.
    export_validation: str | None = None  # FILE.npz
    workers: int = 1  # processes for sampling Xi (the same scenarios for any number)

    def __post_init__(self) -> None:
        check_count("workers", self.workers)
        if self.design_model not in DESIGN_MODELS:
            raise ValueError(
                f"design_model = {self.design_model!r}; valid: {', '.join(DESIGN_MODELS)}"
            )
        if self.export_validation is not None:
            if not str(self.export_validation).endswith(".npz"):
                raise ValueError(
                    f"export_validation = {self.export_validation}: the file must end in .npz"
                )
            if not self.validate:
                raise ValueError(
                    f"export_validation = {self.export_validation} needs validate = N > 0"
                )
        if self.controller not in (*CONTROLLERS, "all"):
            raise ValueError(
                f"controller = {self.controller!r}; valid: {', '.join((*CONTROLLERS, 'all'))}"
            )
        check_range("epsilon", self.epsilon, 0.0, 1.0, open_low=True, open_high=True)
        check_range("beta", self.beta, 0.0, 1.0, open_low=True, open_high=True)
        if self.samples is not None:
            check_count("samples", self.samples)
        if self.solver not in SOLVER_NAMES:
            raise ValueError(f"solver = {self.solver!r}; valid: {', '.join(SOLVER_NAMES)}")
        check_count("seed", self.seed, minimum=0)
        check_count("validate", self.validate, minimum=0)
        self.config()  # the region and mu

    def config(self) -> SynthesisConfig:
        default = SynthesisConfig()
        return dataclasses.replace(
            default,
            region=DRegion(alpha=self.alpha, theta_deg=self.theta, r=self.r),
            samples=self.samples,
            seed=self.seed,
            solver=self.solver,
            epsilon=self.epsilon,
            beta=self.beta,
            mu=self.mu,
            design_model=self.design_model,
        )
