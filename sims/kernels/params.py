"""The parameters of the kernel commands (``rdex kernel ...``), each a validated dataclass that
``--config FILE.yaml`` and ``--set`` are read against."""

from __future__ import annotations

from dataclasses import dataclass, field

from robust_dexterity.models.checks import check_count, check_positive, check_range
from robust_dexterity.synthesis import kernels as K

METHODS = ("exact", "bravo", "certified", "all")


@dataclass
class PendulumParams:
    """``rdex kernel pendulum``: the torque-limited pendulum of Sec. 3.4."""

    length: float = K.THESIS_LENGTH  # m: 1.5 as printed; 2.0 reproduces the reported 1.92
    method: str = "all"  # exact | bravo | certified | all
    # Bravo threshold as a fraction of the state ranges; None: the thesis' 1/50, 1/200, 1/2000.
    threshold: float | None = None
    cells: int = 1000  # cells of the certified inner kernel

    def __post_init__(self) -> None:
        check_positive("length", self.length, "m")
        if self.method not in METHODS:
            raise ValueError(f"method = {self.method!r}; valid: {', '.join(METHODS)}")
        if self.threshold is not None:
            check_range("threshold", self.threshold, 0.0, 1.0, open_low=True, open_high=True)
        check_count("cells", self.cells)


@dataclass
class DoublePendulumParams:
    """``rdex kernel double-pendulum``: certified set and torque-aware filter in simulation."""

    sims: int = 6  # simulations started from states of the certified set
    duration: float = 2.0  # s, each simulation

    def __post_init__(self) -> None:
        check_count("sims", self.sims)
        check_positive("duration", self.duration, "s")


@dataclass
class GilbertTanParams:
    """``rdex kernel gilbert-tan``: the LP admissible set of Sec. 3.2.1 has the thesis' fixed
    limits [2, 5, 10] and dt 0.05 s; nothing to set."""


@dataclass
class KernelParams:
    """The kernel stage of ``rdex demo``: the pendulum at each length, Gilbert-Tan, the double
    pendulum."""

    lengths: list[float] = field(default_factory=lambda: [1.5, 2.0])  # m, printed and fitted
    methods: str = "all"  # exact | bravo | certified | all
    gilbert_tan: bool = True
    double_pendulum: bool = True
    workers: int | None = None  # processes for the reports (None: one per core)

    def __post_init__(self) -> None:
        for length in self.lengths:
            check_positive("lengths", length, "m")
        if self.methods not in METHODS:
            raise ValueError(f"methods = {self.methods!r}; valid: {', '.join(METHODS)}")
        if self.workers is not None:
            check_count("workers", self.workers)
