"""Live re-synthesis of the hand's scenario controllers for a new D-region, off the simulation thread.

The scenarios of a controller do not depend on the region, so each worker builds its batch once
(C^Delta: the 46-point Delta grid; C^Xi: the N = 112 i.i.d. samples of Theorem 1 at the paper's
epsilon = 0.5, beta = 1e-3) and every region change solves only the SDP, by constraint generation
(``synthesis.constraint_generation``). The live synthesis skips the support-scenario search (it
only feeds the a-posteriori epsilon of the gain files, and is most of their time), so a region takes
a few seconds instead of ~17 s. A gain is returned only after ``dregion.verify_solution`` checked
every LMI on every scenario and the unscaled closed-loop poles lie in the region: a
:class:`CertifiedGain`. Anything else raises, and the caller keeps its old gain.

The work runs in a separate process (:class:`BackgroundSynthesizer`): the SDP solver holds the GIL
for seconds, which would stall a simulation thread.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from robust_dexterity.synthesis.constraint_generation import solve_constraint_generation
from robust_dexterity.synthesis.controllers import (
    SynthesisConfig,
    balanced_scenarios,
    required_samples,
)
from robust_dexterity.synthesis.dregion import (
    DRegion,
    ProgramSpec,
    closed_loop_poles,
    pole_region_margins,
    verify_solution,
)
from robust_dexterity.synthesis.scenarios import delta_grid, sample_scenarios

LIVE_CONTROLLERS = ("delta", "feas")  # C^Delta and C^Xi_feas (C^Xi_opt needs N = 111714)


@dataclass(frozen=True)
class CertifiedGain:
    """A gain L_c (SI, (3, 6)) whose LMIs were verified on every scenario of its program."""

    controller: str
    region: DRegion
    gain: np.ndarray
    gamma: float
    n_scenarios: int
    max_lmi_violation: float  # <= 0 up to the tolerance: the certificate
    min_pole_margin: float  # > 0: every scenario's closed-loop poles inside the region
    seconds: float


@lru_cache(maxsize=4)
def _balanced_batch(controller: str, seed: int):
    if controller == "delta":
        batch = delta_grid()
    else:
        n = required_samples("feas", SynthesisConfig())["N"]
        batch = sample_scenarios("xi", n, seed=seed)
    shell, a_hat, b_hat = balanced_scenarios(controller, batch, SynthesisConfig(), in_place=False)
    return batch, shell.state_scaling, a_hat, b_hat


def certified_gain(controller: str, region: DRegion, seed: int = 0) -> CertifiedGain:
    """Synthesizes and certifies ``controller`` ("delta" | "feas") for ``region``; raises
    ``RegionInfeasibleError`` (a RuntimeError) when no gain exists, ``VerificationError`` when the
    solution fails the independent check."""
    if controller not in LIVE_CONTROLLERS:
        raise ValueError(f"controller={controller!r}; live re-synthesis: {LIVE_CONTROLLERS}")
    start = time.perf_counter()
    batch, scaling, a_hat, b_hat = _balanced_batch(controller, seed)
    spec = ProgramSpec(region, 1.0)
    result = solve_constraint_generation(a_hat, b_hat, spec, seed=seed, find_support=False)
    check = verify_solution(a_hat, b_hat, result.solution, spec)
    gain = result.solution.gain / scaling[None, :]
    margins = pole_region_margins(closed_loop_poles(batch.A, batch.B, gain), region)
    if (margins <= 0).any():
        raise RuntimeError("the unscaled closed loop leaves the D-region (numerics)")
    return CertifiedGain(
        controller=controller,
        region=region,
        gain=gain,
        gamma=float(result.solution.gamma),
        n_scenarios=int(a_hat.shape[0]),
        max_lmi_violation=float(check["max_lmi_violation"]),
        min_pole_margin=float(margins.min()),
        seconds=time.perf_counter() - start,
    )


class BackgroundSynthesizer:
    """One worker process; ``submit`` returns a Future of :func:`certified_gain`."""

    def __init__(self):
        self._pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=1, mp_context=multiprocessing.get_context("spawn")
        )

    def submit(self, controller: str, region: DRegion) -> concurrent.futures.Future:
        return self._pool.submit(certified_gain, controller, region)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
