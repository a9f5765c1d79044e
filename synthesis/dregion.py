"""D-region pole placement by LMIs (paper Sec. III-A, eqs. (15)-(21), normalised as in (27)-(28)).

The closed loop of ``x' = A x + B u`` under ``u = e - L_c x`` (15) is ``A - B L_c``. With ``P`` symmetric,
``Y = L_c P`` and ``X = A P - B Y = (A - B L_c) P`` the three region LMIs of Chilali & Gahinet (1996) are

* decay (17):  ``X + X^T + 2 alpha P  <=  gamma I``                 (half-plane ``Re s < -alpha``)
* disk (18):   ``[[-r P, X], [X^T, -r P]]  <=  gamma I``              (disk ``|s| < r``)
* sector (19): ``[[sin(th) (X + X^T), cos(th) (X - X^T)],
                 [cos(th) (X^T - X), sin(th) (X + X^T)]]  <=  gamma I`` (``|Im s| < -Re s tan(th)``)

plus ``-P <= gamma I`` (20) and ``gamma < 0`` (21). Every LMI is built as ``F_0 + sum_j z_j F_j >= 0`` from
numeric coefficient matrices over a fixed basis ``z = (vech P, vec Y, gamma)`` of the decision variables.

As printed, (16)-(21) is homogeneous in ``(P, Y, gamma)`` and unbounded below (scale a feasible point).
The program solved here adds the bounds of (27): ``P <= mu I`` and ``||Y||_2 <= mu`` as the LMI
``[[mu I, Y], [Y^T, mu I]] >= 0``; ``P >= 0`` already follows from (20) once ``gamma < 0``. Sign (21) is not
imposed in the solve but checked afterwards, so an unreachable region gives a diagnosis rather than a bare
"infeasible". Theorem 2's constraint margin (28) tightens the three scenario LMIs to ``<= (gamma - margin) I``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.solvers import ClarabelSolver, CsdpSolver, MathematicalProgram, MosekSolver, ScsSolver
from robust_dexterity.models.checks import check_finite, check_positive, check_range

REGION_LMIS = ("decay", "disk", "sector")
REGION_LABELS = {
    "decay": "decay half-plane (17) Re s < -alpha",
    "disk": "disk (18) |s| < r",
    "sector": "damping sector (19) |Im s| < -Re s tan(theta)",
    "positivity": "positivity (20) -P < gamma I",
    "sign": "gamma < 0 (21)",
}
SOLVER_NAMES = ("clarabel", "scs", "csdp", "mosek")
DEFAULT_CHUNK = 32768


@dataclass(frozen=True)
class DRegion:
    """The D-region of Sec. IV-C: poles with ``Re s < -alpha``, ``|s| < r`` and damping >= cos(theta)."""

    alpha: float = 0.5  # decay rate: Re(pole) < -0.5 (Sec. IV-C)
    theta_deg: float = (
        30.0  # sector half-angle from the negative real axis: zeta >= cos 30 deg = 0.866
    )
    r: float = 7.0  # disk radius: maximal dynamics (Sec. IV-C)

    def __post_init__(self) -> None:
        check_finite("DRegion.r", self.r)
        check_positive("DRegion.alpha", self.alpha, "1/s", allow_zero=True)  # the decay rate
        check_range(  # the sector half-angle
            "DRegion.theta_deg", self.theta_deg, 0.0, 90.0, "deg", open_low=True, open_high=True
        )
        if self.r <= self.alpha:
            raise ValueError(
                f"empty D-region: the {REGION_LABELS['disk']} with r={self.r} does not meet the "
                f"{REGION_LABELS['decay']} with alpha={self.alpha}; r must exceed alpha"
            )

    @property
    def theta(self) -> float:
        return math.radians(self.theta_deg)

    @property
    def min_damping(self) -> float:
        """Smallest damping ratio of a pole inside the sector: cos(theta)."""
        return math.cos(self.theta)


def region_outline(region: DRegion, n: int = 200) -> np.ndarray:
    """Boundary of the D-region (complex points, counter-clockwise) for plots."""
    t = math.tan(region.theta)
    # Segment on Re s = -alpha, sector edge up to the disk, arc of the disk, sector edge back.
    angles = np.linspace(math.pi - region.theta, math.pi + region.theta, n)
    arc = region.r * np.exp(1j * angles)
    arc = arc[arc.real <= -region.alpha]
    top = -region.alpha + 1j * region.alpha * t
    bottom = np.conj(top)
    return np.concatenate([[bottom, top], arc, [bottom]])


@dataclass(frozen=True)
class ProgramSpec:
    """What is solved besides the scenarios: the region, the normalisation bound mu of (27) and the
    constraint margin of Theorem 2 / (28) (0 for the plain program (16))."""

    region: DRegion = dataclasses.field(default_factory=DRegion)
    mu: float = 1.0  # (27): 0 <= P <= mu I, ||Y|| <= mu; the paper leaves mu free
    margin: float = 0.0  # (28): f + margin <= 0 on every scenario LMI

    def __post_init__(self) -> None:
        check_positive("ProgramSpec.mu", self.mu)
        check_positive("ProgramSpec.margin", self.margin, allow_zero=True)

    def infeasible_by_construction(self) -> str | None:
        """Why no scenario, model or solver can satisfy this program, or None. The disk LMI (18)
        has lambda_max >= -r lambda_min(P) >= -r mu for every 0 <= P <= mu I (the unit vector
        [u; 0], u P's eigenvector of its smallest eigenvalue), and (28) asks lambda_max + margin
        <= gamma < 0: impossible when margin >= r mu (docs/synthesis.md)."""
        bound = self.region.r * self.mu
        if self.margin < bound:
            return None
        return (
            f"D-region infeasible by construction: margin = {self.margin:.6g} >= r mu = "
            f"{bound:.6g}, and every P <= mu I gives the disk LMI (18) a largest eigenvalue >= "
            f"-r mu, so lambda_max + margin <= gamma < 0 has no solution whatever the scenarios "
            "(docs/synthesis.md)"
        )


@dataclass
class LMISolution:
    """A solved (and, once ``verify_solution`` passed, verified) program."""

    P: np.ndarray
    Y: np.ndarray
    gamma: float
    solver: str
    status: str
    solve_time: float
    n_scenarios: int

    @property
    def gain(self) -> np.ndarray:
        """L_c = Y P^{-1}, so that u = e - L_c x (15) closes the loop as A - B L_c."""
        return np.linalg.solve(self.P.T, self.Y.T).T

    @property
    def z(self) -> np.ndarray:
        return pack(self.P, self.Y, self.gamma)


class VerificationError(RuntimeError):
    """A solution fails an LMI or a pole lies outside the region on some scenario."""


class RegionInfeasibleError(RuntimeError):
    """No gain places every scenario's poles in the region (within the normalisation)."""


def check_batch(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, n, n) and (N, n, m) float arrays, finite, same N."""
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.ndim == 2:
        A = A[None]
    if B.ndim == 2:
        B = B[None]
    if A.ndim != 3 or A.shape[1] != A.shape[2]:
        raise ValueError(f"A must have shape (N, n, n), got {A.shape}")
    if B.ndim != 3 or B.shape[:2] != A.shape[:2]:
        raise ValueError(f"B must have shape (N, n, m) with A of shape {A.shape}, got {B.shape}")
    if A.shape[0] == 0:
        raise ValueError("the scenario batch is empty (N = 0)")
    if not (np.isfinite(A).all() and np.isfinite(B).all()):
        raise ValueError("A and B must be finite")
    return A, B


# ---- decision-variable basis ----------------------------------------------------------------


def n_decision(n: int, m: int) -> int:
    """Scalar decision variables of (16): vech P, vec Y and gamma."""
    return n * (n + 1) // 2 + n * m + 1


def basis(n: int, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(P_j, Y_j, gamma_j) for each scalar decision variable j, in the order of ``pack``."""
    rows, cols = np.triu_indices(n)
    d = n_decision(n, m)
    p_basis = np.zeros((d, n, n))
    y_basis = np.zeros((d, m, n))
    g_basis = np.zeros(d)
    j = np.arange(rows.size)
    p_basis[j, rows, cols] = 1.0
    p_basis[j, cols, rows] = 1.0
    k = rows.size + np.arange(m * n)
    y_basis.reshape(d, m * n)[k, np.arange(m * n)] = 1.0
    g_basis[-1] = 1.0
    return p_basis, y_basis, g_basis


def pack(P: np.ndarray, Y: np.ndarray, gamma: float) -> np.ndarray:
    rows, cols = np.triu_indices(P.shape[0])
    return np.concatenate([P[rows, cols], Y.ravel(), [gamma]])


def unpack(z: np.ndarray, n: int, m: int) -> tuple[np.ndarray, np.ndarray, float]:
    rows, cols = np.triu_indices(n)
    P = np.zeros((n, n))
    P[rows, cols] = z[: rows.size]
    P[cols, rows] = z[: rows.size]
    Y = np.asarray(z[rows.size : rows.size + m * n]).reshape(m, n)
    return P, Y, float(z[-1])


# ---- the region LMIs, batched over scenarios (and over basis elements) ------------------------


def _t(M: np.ndarray) -> np.ndarray:
    return np.swapaxes(M, -1, -2)


def closed_loop_x(A: np.ndarray, B: np.ndarray, P: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """X = A P - B Y, broadcast over leading axes."""
    return A @ P - B @ Y


def decay_matrix(X: np.ndarray, P: np.ndarray, region: DRegion) -> np.ndarray:
    return X + _t(X) + 2.0 * region.alpha * P


def disk_matrix(X: np.ndarray, P: np.ndarray, region: DRegion) -> np.ndarray:
    """``[[-r P, X], [X^T, -r P]]``, assembled into one array (``np.block`` on a stack of 10^5
    matrices cost as much as their eigenvalues)."""
    shape = np.broadcast_shapes(X.shape, np.shape(P))
    n = shape[-1]
    out = np.empty((*shape[:-2], 2 * n, 2 * n), dtype=np.result_type(X, P))
    out[..., :n, :n] = -region.r * P
    out[..., n:, n:] = -region.r * P
    out[..., :n, n:] = X
    out[..., n:, :n] = _t(X)
    return out


def sector_matrix(X: np.ndarray, region: DRegion) -> np.ndarray:
    s, c = math.sin(region.theta), math.cos(region.theta)
    S, K = X + _t(X), X - _t(X)
    return np.block([[s * S, c * K], [-c * K, s * S]])


def sector_hermitian(X: np.ndarray, region: DRegion) -> np.ndarray:
    """The n x n Hermitian matrix whose real form is ``sector_matrix``: same eigenvalues, each once.

    ``[[R, -I], [I, R]]`` is the real form of ``R + iI``; here R = sin(th) S and I = -cos(th) K.
    """
    s, c = math.sin(region.theta), math.cos(region.theta)
    return s * (X + _t(X)) - 1j * c * (X - _t(X))


def lmi_max_eigenvalues(
    A: np.ndarray,
    B: np.ndarray,
    P: np.ndarray,
    Y: np.ndarray,
    region: DRegion,
    *,
    chunk: int = DEFAULT_CHUNK,
) -> np.ndarray:
    """(N, 3) largest eigenvalues of the decay, disk and sector matrices on every scenario (before
    subtracting gamma), chunked so memory stays bounded for any N."""
    N = A.shape[0]
    out = np.empty((N, 3))
    for start in range(0, N, chunk):
        stop = min(start + chunk, N)
        X = closed_loop_x(A[start:stop], B[start:stop], P, Y)
        out[start:stop, 0] = np.linalg.eigvalsh(decay_matrix(X, P, region))[:, -1]
        out[start:stop, 1] = np.linalg.eigvalsh(disk_matrix(X, P, region))[:, -1]
        out[start:stop, 2] = np.linalg.eigvalsh(sector_hermitian(X, region))[:, -1]
    return out


def lmi_violations(
    A: np.ndarray,
    B: np.ndarray,
    P: np.ndarray,
    Y: np.ndarray,
    level: float,
    region: DRegion,
    *,
    floor: float,
    chunk: int = DEFAULT_CHUNK,
    exact_limit: int | None = None,
) -> np.ndarray:
    """(N, 3) violations lambda_max(M_k) - level, exact wherever they are >= -floor (floor > 0),
    and otherwise an upper bound (-floor): enough to rank violated scenarios and to certify.

    ``exact_limit``: at most that many scenarios per LMI get eigenvalues; when more fail the
    screen (the early rounds of constraint generation, where a fifth of 10^6 scenarios can be
    violated), those with the largest Rayleigh-quotient lower bound of lambda_max get them and
    the others are ``+inf`` ("failed the screen, not evaluated"). None: every one (certificates).

    Screen first, eigenvalues only where needed: lambda_max(M_k) < s = level - floor iff
    s I - M_k is positive definite, a Cholesky factorization per scenario in compiled code
    (``synthesis.lmi_kernel``) rather than eigenvalues. For the disk matrix (2n x 2n), with R = r P + s I > 0, Schur's complement reduces
    that to the n x n matrix R - X^T R^-1 X (R common to all scenarios). Only
    scenarios failing a screen get their exact eigenvalues (``eigvalsh``).
    """
    from robust_dexterity.synthesis.lmi_kernel import screen  # Numba, compiled once

    n = A.shape[1]
    s = level - floor
    eye = np.eye(n)
    R = region.r * P + s * eye
    schur = bool(np.linalg.eigvalsh(R)[0] > 0)
    # s I - M_disk > 0 iff R - X^T R^-1 X > 0; with R = L L^T that is R - Z^T Z, Z = L^-1 X.
    l_inv = np.linalg.inv(np.linalg.cholesky(R)) if schur else eye
    sn, cs = math.sin(region.theta), math.cos(region.theta)
    fail, proxy = screen(
        np.ascontiguousarray(A, dtype=float),
        np.ascontiguousarray(B, dtype=float),
        np.ascontiguousarray(P, dtype=float),
        np.ascontiguousarray(Y, dtype=float),
        np.ascontiguousarray(s * eye - 2.0 * region.alpha * P),
        s,
        sn,
        cs,
        np.ascontiguousarray(R),
        np.ascontiguousarray(l_inv),
        schur,
        float(region.r),
    )
    out = np.full(fail.shape, -floor)
    matrices = (
        lambda X: decay_matrix(X, P, region),
        lambda X: disk_matrix(X, P, region),
        lambda X: sector_hermitian(X, region),
    )
    for column, matrix in enumerate(matrices):
        failed = np.flatnonzero(fail[:, column])
        if exact_limit is not None and failed.size > exact_limit:
            # The screen's Rayleigh lower bounds rank the failures; the best get eigenvalues.
            ranked = proxy[failed, column]
            keep = np.sort(failed[np.argpartition(-ranked, exact_limit)[:exact_limit]])
            out[np.setdiff1d(failed, keep, assume_unique=True), column] = np.inf
            failed = keep
        for start in range(0, failed.size, chunk):
            idx = failed[start : start + chunk]
            X = A[idx] @ P - B[idx] @ Y
            top = np.linalg.eigvalsh(matrix(X))[:, -1] - level
            # The disk's eigenvalues are exact where >= -floor; below, -floor is the bound.
            out[idx, column] = np.maximum(top, -floor) if column == 1 else top
    return out


def lmi_coefficients(
    A: np.ndarray, B: np.ndarray, spec: ProgramSpec, regions: Sequence[str] = REGION_LMIS
) -> dict[str, np.ndarray]:
    """Numeric coefficients of ``(gamma - margin) I - M_k(P, Y) >= 0`` per scenario and LMI k:
    arrays (N, d + 1, q, q) holding F_0, F_1..F_d for the basis of ``basis``."""
    n, m = A.shape[1], B.shape[2]
    p_basis, y_basis, g_basis = basis(n, m)
    # Broadcast scenarios (axis 0) against basis elements (axis 1).
    X = closed_loop_x(A[:, None], B[:, None], p_basis[None], y_basis[None])
    out = {}
    for name in regions:
        if name == "decay":
            M = decay_matrix(X, p_basis[None], spec.region)
        elif name == "disk":
            M = disk_matrix(X, p_basis[None], spec.region)
        elif name == "sector":
            M = sector_matrix(X, spec.region)
        else:
            raise ValueError(f"unknown region LMI {name!r}; valid: {REGION_LMIS}")
        q = M.shape[-1]
        eye = np.eye(q)
        F = np.empty((A.shape[0], M.shape[1] + 1, q, q))
        F[:, 0] = -spec.margin * eye
        F[:, 1:] = g_basis[None, :, None, None] * eye - M
        out[name] = F
    return out


# ---- solving ----------------------------------------------------------------------------------


def make_solver(name: str):
    """A Drake solver by name: clarabel (default), scs, csdp or mosek (when licensed)."""

    classes = {
        "clarabel": ClarabelSolver,
        "scs": ScsSolver,
        "csdp": CsdpSolver,
        "mosek": MosekSolver,
    }
    key = str(name).lower()
    if key not in classes:
        raise ValueError(f"unknown solver {name!r}; valid: {', '.join(SOLVER_NAMES)}")
    solver = classes[key]()
    if not solver.available():
        raise ValueError(f"solver {key} is not available in this Drake build")
    if not solver.enabled():
        raise ValueError(
            f"solver {key} is not enabled (MOSEK needs a license: MOSEKLM_LICENSE_FILE)"
        )
    return solver


def solve_region_program(
    A: np.ndarray,
    B: np.ndarray,
    spec: ProgramSpec | None = None,
    *,
    solver: str = "clarabel",
    regions: Sequence[str] = REGION_LMIS,
    require_region: bool = True,
    lmi_mask: np.ndarray | None = None,
) -> LMISolution:
    """min gamma s.t. the region LMIs on every scenario of the batch, (20) and the mu-bounds of (27).

    ``lmi_mask`` (N, len(regions)) bool, optional: only the LMIs it marks enter the program
    (constraint generation keeps the near-active ones; a scenario is rarely active in more than one
    of its three LMIs, and the solver's time grows with the number of LMIs).

    Raises RuntimeError naming the solver and its status when the solver fails, and
    ``RegionInfeasibleError`` naming the failing region when the optimum has gamma >= 0 (so (21)
    cannot hold), unless ``require_region`` is False.
    """

    spec = ProgramSpec() if spec is None else spec
    A, B = check_batch(A, B)
    N, n, m = A.shape[0], A.shape[1], B.shape[2]
    if lmi_mask is None:
        lmi_mask = np.ones((N, len(regions)), dtype=bool)
    lmi_mask = np.asarray(lmi_mask, dtype=bool)
    if lmi_mask.shape != (N, len(regions)):
        raise ValueError(
            f"lmi_mask has shape {lmi_mask.shape}; it must be (N, regions) = {(N, len(regions))}"
        )
    prog = MathematicalProgram()
    P = prog.NewSymmetricContinuousVariables(n, "P")
    Y = prog.NewContinuousVariables(m, n, "Y")
    gamma = prog.NewContinuousVariables(1, "gamma")
    rows, cols = np.triu_indices(n)
    z = np.concatenate([P[rows, cols], Y.ravel(), gamma])
    d = z.size
    p_basis, y_basis, g_basis = basis(n, m)

    # Scenario LMIs, built from numeric coefficients a chunk of scenarios at a time.
    for start in range(0, N, 256):
        coeffs = lmi_coefficients(A[start : start + 256], B[start : start + 256], spec, regions)
        for k, F in enumerate(coeffs.values()):
            for Fi, kept in zip(F, lmi_mask[start : start + 256, k], strict=True):
                if kept:
                    prog.AddLinearMatrixInequalityConstraint(list(Fi), z)
    eye_n = np.eye(n)
    # (20): gamma I + P >= 0.
    prog.AddLinearMatrixInequalityConstraint(
        [np.zeros((n, n))] + [g * eye_n + Pj for g, Pj in zip(g_basis, p_basis, strict=True)], z
    )
    # (27): mu I - P >= 0 and [[mu I, Y], [Y^T, mu I]] >= 0.
    prog.AddLinearMatrixInequalityConstraint([spec.mu * eye_n] + [-Pj for Pj in p_basis], z)
    zeros_m, zeros_n = np.zeros((m, m)), np.zeros((n, n))
    norm_f = [
        np.block([[spec.mu * np.eye(m), np.zeros((m, n))], [np.zeros((n, m)), spec.mu * eye_n]])
    ]
    norm_f += [np.block([[zeros_m, Yj], [Yj.T, zeros_n]]) for Yj in y_basis]
    prog.AddLinearMatrixInequalityConstraint(norm_f, z)
    prog.AddLinearCost(np.eye(d)[-1], 0.0, z)

    engine = make_solver(solver)
    t0 = time.perf_counter()
    result = engine.Solve(prog)
    elapsed = time.perf_counter() - t0
    status = result.get_solution_result().name
    if not result.is_success():
        raise RuntimeError(f"solver {solver} failed on {N} scenarios: status {status}")
    z_opt = result.GetSolution(z)
    P_opt, Y_opt, g_opt = unpack(z_opt, n, m)
    solution = LMISolution(P_opt, Y_opt, g_opt, solver, status, elapsed, N)
    if require_region and g_opt >= 0:
        raise RegionInfeasibleError(diagnose_infeasibility(A, B, spec, solver=solver, gamma=g_opt))
    return solution


def diagnose_infeasibility(
    A: np.ndarray, B: np.ndarray, spec: ProgramSpec, *, solver: str, gamma: float
) -> str:
    """Names the region LMIs that fail alone (or, if each holds alone, the pairs that fail)."""
    failing = []
    for name in REGION_LMIS:
        alone = solve_region_program(
            A, B, spec, solver=solver, regions=(name,), require_region=False
        )
        if alone.gamma >= 0:
            failing.append(f"{REGION_LABELS[name]} (gamma* = {alone.gamma:.3g} alone)")
    if not failing:
        for i, first in enumerate(REGION_LMIS):
            for second in REGION_LMIS[i + 1 :]:
                pair = solve_region_program(
                    A, B, spec, solver=solver, regions=(first, second), require_region=False
                )
                if pair.gamma >= 0:
                    failing.append(
                        f"{REGION_LABELS[first]} together with {REGION_LABELS[second]}"
                        f" (gamma* = {pair.gamma:.3g})"
                    )
    region = spec.region
    where = (
        f"alpha={region.alpha}, theta={region.theta_deg} deg, r={region.r}, mu={spec.mu}, "
        f"margin={spec.margin:.4g}, {A.shape[0]} scenarios"
    )
    if not failing:
        failing.append("all three region LMIs together")
    return (
        f"D-region infeasible ({where}): best gamma* = {gamma:.4g} >= 0, so (21) fails; "
        f"failing: {'; '.join(failing)}"
    )


# ---- independent verification -------------------------------------------------------------------


def closed_loop_poles(
    A: np.ndarray, B: np.ndarray, gain: np.ndarray, *, chunk: int = DEFAULT_CHUNK
):
    """(N, n) complex poles of A_i - B_i L_c."""
    N = A.shape[0]
    poles = np.empty((N, A.shape[1]), dtype=complex)
    for start in range(0, N, chunk):
        stop = min(start + chunk, N)
        poles[start:stop] = np.linalg.eigvals(A[start:stop] - B[start:stop] @ gain)
    return poles


def pole_region_margins(poles: np.ndarray, region: DRegion) -> np.ndarray:
    """(..., 3) signed margins (> 0 strictly inside) of each pole to the decay half-plane, the disk
    and the sector; the sector's is -Re s sin(theta) - |Im s| cos(theta), the distance to its edge."""
    s, c = math.sin(region.theta), math.cos(region.theta)
    re, im = poles.real, np.abs(poles.imag)
    return np.stack([-region.alpha - re, region.r - np.abs(poles), -re * s - im * c], axis=-1)


def verify_solution(
    A: np.ndarray,
    B: np.ndarray,
    solution: LMISolution,
    spec: ProgramSpec,
    *,
    tol: float = 1e-7,
    chunk: int = DEFAULT_CHUNK,
) -> dict:
    """Checks the solution independently of the solver's status: every LMI eigenvalue on every
    scenario, (20), (21), and the closed-loop poles of A_i - B_i L_c inside the region.

    ``tol`` is relative to the scale max(1, mu). Raises VerificationError naming the scenario and the
    constraint that failed; returns the worst values otherwise.
    """
    A, B = check_batch(A, B)
    scale = max(1.0, spec.mu)
    P, Y, gamma = solution.P, solution.Y, solution.gamma
    if gamma >= 0:
        raise VerificationError(f"{REGION_LABELS['sign']} fails: gamma = {gamma:.6g}")
    p_min = float(np.linalg.eigvalsh(P)[0])
    if -p_min - gamma > tol * scale:
        raise VerificationError(
            f"{REGION_LABELS['positivity']} fails: lambda_max(-P) - gamma = {-p_min - gamma:.3g}"
        )
    lam = lmi_max_eigenvalues(A, B, P, Y, spec.region, chunk=chunk)
    violation = lam - (gamma - spec.margin)
    worst = np.unravel_index(np.argmax(violation), violation.shape)
    if violation[worst] > tol * scale:
        raise VerificationError(
            f"scenario {worst[0]}: {REGION_LABELS[REGION_LMIS[worst[1]]]} LMI violated, largest "
            f"eigenvalue of M - (gamma - margin) I is {violation[worst]:.3g} > {tol * scale:.1g}"
        )
    poles = closed_loop_poles(A, B, solution.gain, chunk=chunk)
    margins = pole_region_margins(poles, spec.region).min(axis=1)  # (N, 3)
    bad = np.unravel_index(np.argmin(margins), margins.shape)
    if margins[bad] <= 0:
        names = ("decay", "disk", "sector")
        raise VerificationError(
            f"scenario {bad[0]}: a closed-loop pole of A - B L_c leaves the "
            f"{REGION_LABELS[names[bad[1]]]} (margin {margins[bad]:.3g})"
        )
    return {
        "max_lmi_violation": float(violation[worst]),
        "min_pole_margin": float(margins[bad]),
        "gamma": gamma,
        "n_scenarios": int(A.shape[0]),
    }
