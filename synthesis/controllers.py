"""The three object-level controllers of Sec. IV-A, their gain files and their validation.

* ``delta``: C^Delta, program (16) on the 46-point grid of Delta at the design equilibrium.
* ``feas``: C^Xi_feas, program (16) on N i.i.d. samples of Xi, N from Theorem 1 / eq. (25).
* ``opt``: C^Xi_opt, the constrained program (28) (mu-bounds, Theorem 2's margin) on the N of eq. (29).

Every program is solved exactly over all its scenarios by constraint generation and verified
independently of the solver. Gains and metadata go to ``<out>/gains/<name>.json`` and are reused while
the spec hash (configuration + a fingerprint of the hand model) is unchanged.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from robust_dexterity.synthesis.constraint_generation import solve_constraint_generation
from robust_dexterity.synthesis.dregion import (
    REGION_LMIS,
    DRegion,
    ProgramSpec,
    RegionInfeasibleError,
    closed_loop_poles,
    lmi_max_eigenvalues,
    n_decision,
    pole_region_margins,
    verify_solution,
)
from robust_dexterity.synthesis.hand_dynamics import check_design_model
from robust_dexterity.synthesis.scenario_bounds import (
    clopper_pearson_upper,
    margin,
    optimality_level,
    sample_size,
    wait_and_judge_epsilon,
)
from robust_dexterity.synthesis.scenarios import (
    DEFAULT_DESIGN_MODEL,
    DELTA_GRID_SIZE,
    delta_grid,
    sample_scenarios,
)
from scipy.linalg import matrix_balance

CONTROLLERS = ("delta", "feas", "opt")
GAIN_FORMAT = 1
N_STATE, N_INPUT = 6, 3
PAPER_LIPSCHITZ = 8.0188  # Sec. IV-C: L_xi2, the largest of the three printed constants
VALIDATION_SEED = 20_241_212  # independent of every synthesis seed used here


@dataclass(frozen=True)
class SynthesisConfig:
    """Everything a controller depends on besides the hand model (defaults: paper Sec. IV-C)."""

    region: DRegion = field(default_factory=DRegion)
    mu: float = 1.0  # (27) normalisation bound; the paper leaves it free
    epsilon: float = 0.5  # Theorem 1 level for C^Xi_feas (Sec. IV-C)
    beta: float = 1e-3  # Theorem 1 confidence parameter for C^Xi_feas (Sec. IV-C)
    epsilon_opt: float = 0.99  # Theorem 2 precision for C^Xi_opt (Sec. IV-C)
    # Sec. IV-C prints "confidence beta = 0.999"; 0.99 is the reading that comes nearest to its
    # N = 111714 (see docs/synthesis.md).
    beta_opt: float = 0.99
    lipschitz_opt: float = PAPER_LIPSCHITZ  # L_xi of Theorem 2
    n_xi_opt: int = 4  # sampled parameters of C^Xi_opt (Sec. IV-C)
    samples: int | None = None  # overrides N of feas/opt (a truncated run, recorded as such)
    seed: int = 0
    solver: str = "clarabel"
    # Solve in balanced state coordinates x = T x_hat (T diagonal, powers of 2): the hand's SI model
    # mixes metres and radians so badly that (27) in raw coordinates leaves gamma* ~ -1e-6.
    balance: bool = True
    # "implemented": the object-level dynamics under law (3) as the loop runs it (default);
    # "paper": the torques-held linearization of eqs. (4)-(10) (docs/hand.md, "Design models").
    design_model: str = DEFAULT_DESIGN_MODEL

    def __post_init__(self) -> None:
        ProgramSpec(self.region, self.mu)  # validates mu
        if self.samples is not None and (
            isinstance(self.samples, bool) or not isinstance(self.samples, int) or self.samples < 1
        ):
            raise ValueError(f"samples must be a positive integer or None, got {self.samples!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        check_design_model(self.design_model)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class ControllerGains:
    """L_c of u = e - L_c x (15), the LMI solution it came from and how it was obtained."""

    name: str
    gain: np.ndarray  # (3, 6), in the model's own coordinates
    P: np.ndarray  # LMI solution in the balanced coordinates x_hat = x / state_scaling
    Y: np.ndarray
    gamma: float
    metadata: dict = field(default_factory=dict)
    state_scaling: np.ndarray = field(default_factory=lambda: np.ones(N_STATE))

    def balanced(
        self, A: np.ndarray, B: np.ndarray, *, in_place: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """The batch in the coordinates P, Y and gamma refer to: T^-1 A T and T^-1 B.
        ``in_place`` overwrites A and B (at 10^6 scenarios a copy is 432 MB)."""
        t = self.state_scaling
        if not in_place:
            return A * t[None, None, :] / t[None, :, None], B / t[None, :, None]
        A *= t[None, None, :]
        A /= t[None, :, None]
        B /= t[None, :, None]
        return A, B

    def unbalanced(self, A_hat: np.ndarray, B_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The inverse of :meth:`balanced`: T A_hat T^-1 and T B_hat (a new array)."""
        t = self.state_scaling
        return A_hat * t[None, :, None] / t[None, None, :], B_hat * t[None, :, None]

    @property
    def spec_hash(self) -> str:
        return self.metadata["spec_hash"]


def check_controller_name(name: str) -> str:
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLERS)}")
    return name


def model_fingerprint(design_model: str = DEFAULT_DESIGN_MODEL) -> str:
    """Hash of the hand model's linearisations on the Delta grid and a few fixed Xi samples: a gain
    file made for another model (or another design model) no longer matches."""

    grid = delta_grid(design_model=design_model)
    probe = sample_scenarios("xi", 8, seed=987_654, design_model=design_model)
    digest = hashlib.sha256()
    for array in (grid.A, grid.B, probe.A, probe.B):
        digest.update(np.round(array, 9).tobytes())
    return digest.hexdigest()[:16]


def spec_hash(name: str, config: SynthesisConfig, fingerprint: str) -> str:
    payload = json.dumps(
        {
            "controller": name,
            "config": config.as_dict(),
            "model": fingerprint,
            "format": GAIN_FORMAT,
        },
        sort_keys=True,
    )
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def required_samples(name: str, config: SynthesisConfig) -> dict:
    """N and the guarantee parameters of each controller, before any truncation by ``samples``."""
    check_controller_name(name)
    d = n_decision(N_STATE, N_INPUT)
    if name == "delta":
        return {"N": DELTA_GRID_SIZE, "n_decision": d, "margin": 0.0, "epsilon_a_priori": None}
    if name == "feas":
        return {
            "N": sample_size(config.epsilon, config.beta, d),
            "n_decision": d,
            "margin": 0.0,
            "epsilon_a_priori": config.epsilon,
            "beta": config.beta,
        }
    level = optimality_level(config.epsilon_opt, config.lipschitz_opt, config.n_xi_opt)
    return {
        "N": sample_size(level, config.beta_opt, d),
        "n_decision": d,
        "margin": margin(config.epsilon_opt, config.lipschitz_opt, config.n_xi_opt),
        "epsilon_a_priori": level,  # Theorem 2 evaluates N(., beta) at (eps / L)^n_xi
        "epsilon_optimality": config.epsilon_opt,
        "beta": config.beta_opt,
        "lipschitz": config.lipschitz_opt,
        "n_xi": config.n_xi_opt,
    }


def balancing_scaling(A: np.ndarray) -> np.ndarray:
    """Diagonal T (powers of 2, so exact) balancing the mean of A (LAPACK gebal, no permutation)."""

    # The mean of |A| a chunk at a time: |A| of 10^6 scenarios at once is 288 MB.
    total = np.zeros(A.shape[1:])
    for start in range(0, A.shape[0], 65536):
        total += np.abs(A[start : start + 65536]).sum(axis=0)
    _, T = matrix_balance(total / A.shape[0], permute=False, separate=True)
    return np.asarray(T[0], dtype=float)


def balanced_scenarios(
    name: str, batch, config: SynthesisConfig, *, in_place: bool = True
) -> tuple[ControllerGains, np.ndarray, np.ndarray]:
    """A gains shell for ``name`` carrying the batch's balancing (ones with ``config.balance``
    False) and the batch's A, B in the balanced coordinates the program is solved in; in place
    by default (the batch is the caller's own, and 10^6 scenarios are 432 MB per copy)."""
    scaling = balancing_scaling(batch.A) if config.balance else np.ones(N_STATE)
    shell = ControllerGains(name, np.zeros((N_INPUT, N_STATE)), None, None, 0.0, {}, scaling)
    A_hat, B_hat = shell.balanced(batch.A, batch.B, in_place=in_place)
    return shell, A_hat, B_hat


def program_spec(name: str, config: SynthesisConfig) -> ProgramSpec:
    """The scenario program of controller ``name``: the config's region and mu, and the margin
    of its theorem."""
    return ProgramSpec(config.region, config.mu, required_samples(name, config)["margin"])


def scenarios_for(
    name: str, config: SynthesisConfig, n: int, *, progress: bool = False, workers: int = 1
):

    if name == "delta":
        return delta_grid(n, design_model=config.design_model)
    return sample_scenarios(
        "xi",
        n,
        seed=config.seed,
        progress=progress,
        design_model=config.design_model,
        lean=True,
        workers=workers,
    )


def synthesize(
    name: str,
    config: SynthesisConfig = SynthesisConfig(),
    *,
    fingerprint: str | None = None,
    progress: Callable[[dict], None] | None = None,
    sampling_progress: bool = False,
    workers: int = 1,
) -> ControllerGains:
    """Solves one controller's scenario program exactly, verifies it, and returns gains + metadata.
    ``workers``: processes for sampling Xi and for the support search (the same scenarios and
    support, so the same gains and guarantee, for any)."""
    check_controller_name(name)
    fingerprint = model_fingerprint(config.design_model) if fingerprint is None else fingerprint
    need = required_samples(name, config)
    n = need["N"] if (name == "delta" or config.samples is None) else config.samples
    spec = ProgramSpec(config.region, config.mu, need["margin"])
    reason = spec.infeasible_by_construction()
    if reason is not None:  # before sampling: no scenario can change it
        raise RegionInfeasibleError(f"{name}: {reason}")
    t0 = time.perf_counter()
    batch = scenarios_for(name, config, n, progress=sampling_progress, workers=workers)
    sampling_time = time.perf_counter() - t0
    shell, A_hat, B_hat = balanced_scenarios(name, batch, config)
    # C^Delta's grid carries no probabilistic guarantee: its support scenarios (one SDP per
    # removal, and near-duplicate grid points) are not needed, so they are not computed.
    find_support = name != "delta"
    result = solve_constraint_generation(
        A_hat,
        B_hat,
        spec,
        solver=config.solver,
        seed=config.seed,
        progress=progress,
        find_support=find_support,
        workers=workers,
    )
    check = verify_solution(A_hat, B_hat, result.solution, spec)
    k = int(result.support.size)
    beta = need.get("beta")
    metadata = {
        "format": GAIN_FORMAT,
        "controller": name,
        "design_model": config.design_model,
        "spec_hash": spec_hash(name, config, fingerprint),
        "model_fingerprint": fingerprint,
        "config": config.as_dict(),
        "seed": None if name == "delta" else config.seed,
        "N": int(n),
        "N_required": int(need["N"]),
        "truncated": bool(n < need["N"]),
        "n_decision": need["n_decision"],
        "margin": need["margin"],
        "support_count": k if find_support else None,
        "support": result.support.tolist() if find_support else None,
        "epsilon_a_priori": need["epsilon_a_priori"],
        "epsilon_a_posteriori": (
            None if (name == "delta" or beta is None) else wait_and_judge_epsilon(n, k, beta)
        ),
        "beta": beta,
        "requirements": need,
        "solver": config.solver,
        "gamma": result.solution.gamma,
        "certificate": result.certificate,
        "max_lmi_eigenvalues": result.max_lmi_eigenvalues,
        "verification": check,
        "rounds": result.rounds,
        "working_set": int(result.working_set.size),
        "time_sampling_s": sampling_time,
        "time_synthesis_s": result.total_time,
        "time_solver_s": result.solve_time,
        "created_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    sol = result.solution
    scaling = shell.state_scaling
    gain = sol.gain / scaling[None, :]  # u = -L_hat x_hat = -(L_hat T^-1) x
    # Same poles in both coordinates; checked on the model's own coordinates as well, the batch
    # unscaled again chunk by chunk (it was balanced in place).
    for start in range(0, n, 65536):
        A, B = shell.unbalanced(A_hat[start : start + 65536], B_hat[start : start + 65536])
        if (pole_region_margins(closed_loop_poles(A, B, gain), config.region) <= 0).any():
            raise RuntimeError(f"{name}: the unscaled closed loop leaves the D-region (numerics?)")
    return ControllerGains(name, gain, sol.P, sol.Y, sol.gamma, metadata, scaling)


def synthesize_max_decay(
    config: SynthesisConfig = SynthesisConfig(),
    *,
    steps: int = 6,
    log: Callable[[dict], None] | None = None,
) -> ControllerGains:
    """C^Xi_feas's program on the same scenarios (Theorem 1's N, or ``config.samples``) with the
    decay rate alpha of the D-region pushed as far as one gain allows: bisection on alpha in
    [config alpha, r cos(theta)) (beyond r cos(theta) the half-plane misses the disk inside the
    sector), each step an exact constraint-generation solve with its certificate. Returns the
    gains of the largest feasible alpha (``metadata["alpha_max"]``), named "feas"; the paper's
    guarantee (Theorem 1, same N, same d) holds for that region."""
    need = required_samples("feas", config)
    n = need["N"] if config.samples is None else config.samples
    batch = scenarios_for("feas", config, n)
    shell, A_hat, B_hat = balanced_scenarios("feas", batch, config)
    region = config.region
    lo, hi = region.alpha, region.r * math.cos(region.theta) * 0.999
    best, history = None, []

    def attempt(alpha):
        trial = DRegion(alpha=alpha, theta_deg=region.theta_deg, r=region.r)
        try:
            res = solve_constraint_generation(
                A_hat,
                B_hat,
                ProgramSpec(trial, config.mu),
                solver=config.solver,
                seed=config.seed,
                find_support=False,
            )
        except RuntimeError:
            res = None
        ok = res is not None and res.solution.gamma < 0 and res.certificate <= 1e-7
        row = {"alpha": alpha, "feasible": ok, "gamma": None if res is None else res.solution.gamma}
        history.append(row)
        if log is not None:
            log(row)
        return res if ok else None

    base = attempt(lo)
    if base is None:
        raise RuntimeError(f"max-decay design: the region at alpha={lo} is already infeasible")
    best = (lo, base)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        res = attempt(mid)
        if res is None:
            hi = mid
        else:
            lo, best = mid, (mid, res)
    alpha, res = best
    scaling = shell.state_scaling
    gain = res.solution.gain / scaling[None, :]
    metadata = {
        "controller": "feas_max_decay",
        "design_model": config.design_model,
        "N": int(n),
        "alpha_max": alpha,
        "alpha_upper": hi,
        "region": {"alpha": alpha, "theta_deg": region.theta_deg, "r": region.r},
        "gamma": res.solution.gamma,
        "certificate": res.certificate,
        "bisection": history,
    }
    return ControllerGains(
        "feas", gain, res.solution.P, res.solution.Y, res.solution.gamma, metadata, scaling
    )


# ---- validation on fresh samples -----------------------------------------------------------------


def validate_gains(
    gains: ControllerGains,
    A: np.ndarray,
    B: np.ndarray,
    region: DRegion,
    *,
    confidence: float = 0.99,
    tol: float = 1e-7,
) -> dict:
    """Empirical frequencies over the batch with which the controller violates its LMIs
    (lambda_max(M) > gamma + tol, as in (24)) and leaves the D-region, with Clopper-Pearson upper
    bounds."""
    n = A.shape[0]
    A_hat, B_hat = gains.balanced(A, B)
    lam = lmi_max_eigenvalues(A_hat, B_hat, gains.P, gains.Y, region)
    # The synthesis accepts eigenvalues up to tol above gamma (active scenarios sit there).
    lam = lam - tol
    lmi_fail = (lam > gains.gamma).any(axis=1)
    poles = closed_loop_poles(A, B, gains.gain)
    margins = pole_region_margins(poles, region)  # (n, 6, 3)
    region_fail = (margins <= 0).any(axis=(1, 2))
    k_lmi, k_region = int(lmi_fail.sum()), int(region_fail.sum())
    meta = gains.metadata
    return {
        "controller": gains.name,
        "samples": n,
        "lmi_violation_rate": k_lmi / n,
        "lmi_violation_upper": clopper_pearson_upper(k_lmi, n, confidence),
        "lmi_violations_by_region": {
            name: int((lam[:, j] > gains.gamma).sum()) for j, name in enumerate(REGION_LMIS)
        },
        "region_exit_rate": k_region / n,
        "region_exit_upper": clopper_pearson_upper(k_region, n, confidence),
        "confidence": confidence,
        "epsilon_a_priori": meta.get("epsilon_a_priori"),
        "epsilon_a_posteriori": meta.get("epsilon_a_posteriori"),
        "max_pole_real": float(poles.real.max()),
        "max_pole_modulus": float(np.abs(poles).max()),
        "poles": poles,
    }


def validation_batch(
    n: int,
    seed: int = VALIDATION_SEED,
    *,
    progress: bool = False,
    design_model: str = DEFAULT_DESIGN_MODEL,
):
    """Fresh Xi scenarios (A and B only) of the design model, independent of every synthesis."""
    return sample_scenarios(
        "xi", n, seed=seed, progress=progress, design_model=design_model, lean=True
    )
