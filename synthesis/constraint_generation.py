"""The exact scenario program at full size by constraint generation.

A direct solve puts all N scenarios' LMIs into one SDP, which stops scaling near N = 1000. Here the SDP
only ever holds a small working set W:

1. solve min gamma on W (``dregion.solve_region_program``);
2. find every scenario whose LMIs fail at that solution, by batched eigenvalues over all N (chunked);
3. add the most violated few to W and repeat, until every scenario holds within ``tol``.

The result is the optimum of the full program: it is optimal on W, a relaxation, and feasible on all N.
Step 2 is screened by Weyl's inequality: once a scenario's violation v_i is known exactly at some point
z_ref, at any later z it is at most ``v_i + ||M_i(z) - M_i(z_ref)|| - (gamma - gamma_ref)``, and
``||M_i(dz)||`` is bounded through ``||dX_i|| <= ||A_i||_F ||dP|| + ||B_i||_F ||dY||``. Only scenarios whose
bound does not rule out a violation are re-evaluated; a full exact pass at the end gives the certificate
(the largest LMI eigenvalue over all N). Support scenarios are verified by removal: scenario i is of
support when the optimum without it is lower.
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import math
import multiprocessing
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from robust_dexterity.synthesis.cores import check_workers, frozen_heap, ignore_sigint, stop_pool
from robust_dexterity.synthesis.dregion import (
    DEFAULT_CHUNK,
    REGION_LMIS,
    LMISolution,
    ProgramSpec,
    RegionInfeasibleError,
    check_batch,
    lmi_violations,
    n_decision,
    solve_region_program,
)


@dataclass
class ConstraintGenerationResult:
    solution: LMISolution
    support: np.ndarray  # verified support scenarios (removal lowers the optimum)
    support_gammas: np.ndarray  # the optimum without each support scenario
    certificate: float  # max over all N scenarios and LMIs of lambda_max(M) - (gamma - margin)
    max_lmi_eigenvalues: dict[
        str, float
    ]  # per region LMI, max over N of lambda_max(M) - (gamma - margin)
    n_scenarios: int
    rounds: int
    full_passes: int  # exact passes over all N before the support search
    evaluations: int  # scenario LMI evaluations, counting each scenario once per evaluation
    solve_time: float  # time inside the SDP solver before the support search
    total_time: float  # including the support search (support_time)
    history: list[dict] = field(default_factory=list)
    # (scenario, region LMI) pairs of the final SDP, LMIs in REGION_LMIS order.
    working_lmis: np.ndarray = field(default_factory=lambda: np.empty((0, 2), dtype=np.int64))
    support_extra_sdps: int = 0  # SDPs beyond the first one per removal
    support_time: float = 0.0

    @property
    def working_set(self) -> np.ndarray:
        """The scenarios holding an LMI of the final SDP (sorted)."""
        return np.unique(self.working_lmis[:, 0])


class _Screen:
    """Exact violations at reference points plus Weyl bounds for every later point."""

    def __init__(self, A: np.ndarray, B: np.ndarray, spec: ProgramSpec, chunk: int):
        self.spec, self.chunk = spec, chunk
        N = A.shape[0]
        self.A, self.B = A, B
        # Norms (Frobenius >= spectral), without an (N, n, n) temporary.
        a, b = A.reshape(N, -1), B.reshape(N, -1)
        self.norm_a = np.sqrt(np.einsum("ij,ij->i", a, a))
        self.norm_b = np.sqrt(np.einsum("ij,ij->i", b, b))
        self.v_ref = np.full((N, 3), np.inf)
        self.ref_id = np.full(N, -1, dtype=np.int64)
        self.refs: list[tuple[np.ndarray, np.ndarray, float]] = []
        self.full_passes = 0
        self.evaluations = 0
        # (solution, (N, 3) violations) of the last pass that evaluated all N exactly, or None.
        self.complete: tuple[LMISolution, np.ndarray] | None = None

    def exact(
        self, idx: np.ndarray | None, sol: LMISolution, exact_limit: int | None = None
    ) -> np.ndarray:
        """Violations lambda_max(M_k) - (gamma - margin) of scenarios idx (all if None): exact down to
        -1e-3 |gamma|, an upper bound below (see ``dregion.lmi_violations``); with
        ``exact_limit``, ``+inf`` for failed screens beyond it (violation not evaluated)."""
        A = self.A if idx is None else self.A[idx]
        B = self.B if idx is None else self.B[idx]
        self.evaluations += A.shape[0]
        level = sol.gamma - self.spec.margin
        # Exact down to -floor (so near-active and violated scenarios are exact), a bound below.
        floor = 1e-3 * abs(sol.gamma) + 1e-9
        return lmi_violations(
            A,
            B,
            sol.P,
            sol.Y,
            level,
            self.spec.region,
            floor=floor,
            chunk=self.chunk,
            exact_limit=exact_limit,
        )

    def record(self, idx: np.ndarray | None, sol: LMISolution, v: np.ndarray) -> None:
        self.refs.append((sol.P.copy(), sol.Y.copy(), sol.gamma))
        rid = len(self.refs) - 1
        if idx is None:
            self.v_ref[:] = v
            self.ref_id[:] = rid
            self.full_passes += 1
        else:
            self.v_ref[idx] = v
            self.ref_id[idx] = rid

    def upper_bounds(self, sol: LMISolution) -> np.ndarray:
        """(N, 3) upper bounds on every scenario's violations at ``sol``."""
        if not self.refs:
            return np.full(self.v_ref.shape, np.inf)
        region = self.spec.region
        dp = np.array([np.linalg.norm(sol.P - P, 2) for P, _, _ in self.refs])
        dy = np.array([np.linalg.norm(sol.Y - Y, 2) for _, Y, _ in self.refs])
        dg = np.array([sol.gamma - g for _, _, g in self.refs])
        rid = self.ref_id
        dp_i = dp[rid]
        dx = self.norm_a * dp_i
        dx += self.norm_b * dy[rid]
        s, c = math.sin(region.theta), math.cos(region.theta)
        # Each LMI's growth, written into the result (at 10^6 scenarios every (N, 3)
        # temporary is 24 MB), then the reference values and the gamma shift.
        out = np.empty(self.v_ref.shape)
        np.multiply(dx, 2.0, out=out[:, 0])
        out[:, 0] += 2.0 * region.alpha * dp_i
        np.multiply(region.r, dp_i, out=out[:, 1])
        out[:, 1] += dx
        np.multiply(dx, 2.0 * (s + c), out=out[:, 2])
        out += self.v_ref
        out -= dg[rid][:, None]
        return out


def _removal_bound(
    screen: _Screen,
    sol: LMISolution,
    v_opt: np.ndarray,
    relaxed: LMISolution,
    removed: int,
    tol: float,
) -> float | None:
    """An upper bound on the optimum without scenario ``removed``, or None.

    ``relaxed`` is optimal without ``removed`` on the working set only. On the segment
    z_t = (1 - t) z* + t z' every violation is convex in t, so z_t is feasible for all scenarios but
    ``removed`` while (1 - t) v_j(z*) + t v_j(z') <= tol for every j; the largest such t gives
    gamma_t = gamma* + t (gamma' - gamma*). v_j(z') is taken exactly only where the Weyl bound from z*
    does not already clear it.
    """
    bounds = screen.upper_bounds(relaxed)  # the last reference is z*, exact on all N
    suspect = np.flatnonzero(bounds.max(axis=1) > tol)
    suspect = suspect[suspect != removed]
    if suspect.size > 0.25 * screen.A.shape[0]:
        return None
    t = 1.0
    if suspect.size:
        v_new = screen.exact(suspect, relaxed)
        v_old = np.minimum(v_opt[suspect], tol)
        over = v_new > tol
        if over.any():
            t = float(np.min((tol - v_old[over]) / (v_new[over] - v_old[over])))
    if t <= 0:
        return None
    return sol.gamma + t * (relaxed.gamma - sol.gamma)


@dataclass
class _RemovalSearch:
    """What every removal of the support search starts from: the screen at z* (restored after
    each removal, so removals are independent of each other and of their order)."""

    screen: _Screen
    sol: LMISolution
    v_final: np.ndarray  # exact violations at z* on all N
    working: np.ndarray  # (N, 3) the final SDP's pairs
    near: np.ndarray  # flat indices of the near-active pairs outside it
    threshold: float  # gamma below this without i: i is of support
    tol_abs: float
    common: dict  # _generate's settings

    def run(self, i: int) -> tuple[float, float, int, int]:
        """(an upper bound on the optimum without i, or that optimum; solver time; SDPs beyond the
        first; scenario evaluations). The bound is below ``threshold`` iff i is of support."""
        screen, sol, threshold = self.screen, self.sol, self.threshold
        reduced = self.working.copy()
        reduced.ravel()[self.near] = True
        reduced[i] = False
        pool = np.ones(reduced.shape[0], dtype=bool)
        pool[i] = False
        saved = (screen.v_ref.copy(), screen.ref_id.copy(), list(screen.refs), screen.evaluations)
        proof: list[float] = []

        def settled(relaxed: LMISolution) -> bool:
            # Stop as soon as "is the optimum without i below threshold" is answered: a
            # relaxation at or above it says no; a feasible point on the segment below it yes.
            if relaxed.gamma >= threshold:
                return True
            b = _removal_bound(screen, sol, self.v_final, relaxed, i, self.tol_abs)
            if b is not None and b < threshold:
                proof.append(b)
                return True
            return False

        try:
            without, _, solve_time, rounds = _generate(
                screen,
                pool,
                reduced,
                require_region=False,
                history=None,
                progress=None,
                stop=settled,
                **self.common,
            )
            evaluations = screen.evaluations - saved[3]
        finally:
            screen.v_ref, screen.ref_id, screen.refs, screen.evaluations = saved
        return (proof[0] if proof else without.gamma), solve_time, rounds - 1, evaluations


# The support search a worker process inherited when it forked (set just before its pool forks).
_worker_search: _RemovalSearch | None = None


def _worker_removal(i: int) -> tuple[float, float, int, int]:
    """One removal in a worker process, on the search it inherited."""
    return _worker_search.run(i)


class _RemovalWorkers:
    """Worker processes for the support search's removals, forked from this process when the search
    begins. They inherit the search (the scenarios and the screen at z*, shared copy-on-write), the
    compiled screen and the loaded solver, so they start in milliseconds; spawned interpreters
    importing numpy, Drake and the screen took about 2 s of a core, which two cores could not hide.

    The fork is safe here: with the fork start method the pool forks all its workers at its first
    task, before it starts its own threads, and the search runs on this thread alone (the screen's
    threads are joined after every pass), from a frozen heap (``cores.frozen_heap``)."""

    def __init__(self, count: int, search: _RemovalSearch):
        global _worker_search
        self.count = count
        with contextlib.ExitStack() as heap:
            # Frozen while the pool lives; unfrozen at once if the pool cannot be created.
            heap.enter_context(frozen_heap())
            self.pool = concurrent.futures.ProcessPoolExecutor(
                count, mp_context=multiprocessing.get_context("fork"), initializer=ignore_sigint
            )
            self._heap = heap.pop_all()
        _worker_search = search

    def submit(self, i: int):
        return self.pool.submit(_worker_removal, i)

    def close(self) -> None:
        global _worker_search
        stop_pool(self.pool)
        _worker_search = None
        self._heap.close()


def _removals(search: _RemovalSearch, candidates: list[int], workers: _RemovalWorkers | None):
    """(i, search.run(i)) for every candidate, in the candidates' order: in this process alone, or
    with the workers, all taking the next candidate in order when free (a worker is handed its next
    one as soon as it answers, so the long removals spread out). The workers fork at the first
    candidate handed to them, before this process has run a removal, so they inherit the search at
    z*. The answers do not depend on who computes them."""
    if workers is None or len(candidates) < 2:
        for i in candidates:
            yield i, search.run(i)
        return

    results: dict[int, tuple[float, float, int, int]] = {}
    todo = collections.deque(candidates)
    at_workers: dict[int, concurrent.futures.Future] = {}  # handed out, not answered
    answered: dict[int, concurrent.futures.Future] = {}
    lock = threading.Lock()  # todo, at_workers, answered: this thread's and the pool's callbacks

    def feed() -> None:
        # Hand a free worker the next candidate.
        with lock:
            if not todo or len(at_workers) >= workers.count:
                return
            i = todo.popleft()
            future = at_workers[i] = workers.submit(i)
        future.add_done_callback(lambda future, i=i: on_answer(i, future))

    def on_answer(i: int, future) -> None:
        with lock:
            if at_workers.get(i) is future:
                del at_workers[i]
                answered[i] = future
        feed()

    while True:
        with lock:
            i = todo.popleft() if todo else None
        if i is not None:
            for _ in range(workers.count):
                feed()  # the next ones to the free workers
            results[i] = search.run(i)
            continue
        with lock:
            held = dict(at_workers)
        if not held:
            break
        concurrent.futures.wait(list(held.values()), return_when=concurrent.futures.FIRST_COMPLETED)
    for i, future in answered.items():
        results.setdefault(i, future.result())
    for i in candidates:
        yield i, results[i]


# Faster settings for solve_constraint_generation, not its defaults: SDPs of about half the LMIs,
# the same optimum, but where its face is flat in (P, Y) another point of it, so the gains the
# designs store would change (docs/synthesis.md, "Fewer LMIs per SDP").
FASTER_SETTINGS = {"n_initial": 5, "add_per_round": 5, "drop_near": 10.0}

# Near-active (scenario, LMI) pairs added to each removal's first SDP in the support search.
NEAR_ACTIVE_LMIS = 8

# A full pass ranks at most this many screen failures per LMI by their eigenvalues (the rest are
# evaluated in a later round if they still fail); the certificate pass evaluates every one.
EXACT_PER_PASS = 20_000


def _pick(viol: np.ndarray, idx: np.ndarray, tol: float, k: int) -> np.ndarray:
    """(scenario, LMI) pairs to add: the violated LMIs of up to k violated scenarios, the worst of
    each region LMI first, then the worst overall."""
    worst = viol.max(axis=1)
    chosen: list[int] = []
    for col in range(viol.shape[1]):
        j = int(np.argmax(viol[:, col]))
        if viol[j, col] > tol and j not in chosen:
            chosen.append(j)
    # Only the k + (LMIs) worst can be picked: order those, not all N.
    top = min(worst.size, k + viol.shape[1])
    order = np.argpartition(-worst, top - 1)[:top] if top < worst.size else np.arange(worst.size)
    order = order[np.argsort(-worst[order], kind="stable")]
    for j in order:
        if len(chosen) >= k or worst[j] <= tol:
            break
        if j not in chosen:
            chosen.append(int(j))
    rows = np.array(chosen[: max(k, viol.shape[1])], dtype=np.int64)
    hit_rows, hit_cols = np.nonzero(viol[rows] > tol)
    return np.column_stack([idx[rows[hit_rows]], hit_cols]).astype(np.int64)


def _sdp(working: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The scenarios holding an LMI of the working set, and their rows of it."""
    w = np.flatnonzero(working.any(axis=1))
    return w, working[w]


def _generate(
    screen: _Screen,
    pool_mask: np.ndarray,
    working: np.ndarray,
    *,
    solver: str,
    tol: float,
    add_per_round: int,
    max_rounds: int,
    full_fraction: float,
    require_region: bool,
    history: list[dict] | None,
    progress: Callable[[dict], None] | None,
    drop_inactive: float | None = None,
    drop_near: float = math.inf,
    stop: Callable[[LMISolution], bool] | None = None,
) -> tuple[LMISolution, np.ndarray, float, int]:
    """Constraint generation over the scenarios in ``pool_mask``; returns the solution, the working set,
    the time in the solver and the number of rounds. Does not do the final certificate pass.
    ``working`` (N, 3) bool marks the (scenario, region LMI) pairs in the SDP: a scenario enters
    with its violated LMIs only, since it is rarely active in more than one (the solver's time
    grows with the LMIs, not the scenarios). ``stop(sol)`` True ends it early at the working-set
    solution (it answered the caller's question)."""
    A, B, spec = screen.A, screen.B, screen.spec
    solve_time = 0.0
    working = working.copy()
    # Anti-cycling: the optimum's face is often flat in the variables other than gamma, so the
    # solver may answer with another point of it when a scenario enters; dropping the scenarios
    # inactive there and re-adding them can then repeat two points forever (seen at N = 20 000
    # hand scenarios). A pair dropped once and added again stays in the SDP, so every pair is
    # dropped at most once per call and generation ends. (A pair in the SDP that was dropped
    # before has come back: it only leaves the SDP by being dropped.)
    dropped = np.zeros_like(working) if drop_inactive is not None else None
    for rnd in range(1, max_rounds + 1):
        w, mask = _sdp(working)
        sol = solve_region_program(
            A[w], B[w], spec, solver=solver, require_region=require_region, lmi_mask=mask
        )
        solve_time += sol.solve_time
        if stop is not None and stop(sol):
            return sol, working, solve_time, rnd
        left = 0  # pairs dropped at this round's pass
        suspect = np.flatnonzero(pool_mask & (screen.upper_bounds(sol).max(axis=1) > -tol))
        if suspect.size > full_fraction * pool_mask.sum():
            if 2 * pool_mask.sum() < pool_mask.size:
                # A subsample (the presolve): a pass over the pool only.
                idx = np.flatnonzero(pool_mask)
                viol = screen.exact(idx, sol, EXACT_PER_PASS)
                screen.record(idx, sol, viol)
                v = screen.v_ref  # the pool's rows are the values just computed
            else:
                v = screen.exact(None, sol, EXACT_PER_PASS)
                screen.record(None, sol, v)
                idx = np.flatnonzero(pool_mask)
                viol = v if idx.size == v.shape[0] else v[idx]
            if drop_inactive is not None:
                worst_now = viol.max()
                # inf: at any violation (inf * |gamma| would be nan at gamma = 0).
                near = math.isinf(drop_near) or worst_now <= drop_near * abs(sol.gamma)
                if worst_now > tol and near:
                    # Scenarios clearly inactive at the current optimum leave the SDP: the optimum
                    # of the smaller set is still the current point (only active constraints carry
                    # multipliers), so gamma keeps rising monotonically while the SDP stays small.
                    floor = -drop_inactive * abs(sol.gamma)
                    drop = working & (v < floor) & ~dropped
                    dropped |= drop
                    left = int(drop.sum())
                    working &= ~drop
        else:
            viol = screen.exact(suspect, sol, EXACT_PER_PASS) if suspect.size else np.empty((0, 3))
            if suspect.size:
                screen.record(suspect, sol, viol)
            idx = suspect
        unknown = np.isinf(viol)
        known = np.where(unknown, -math.inf, viol) if unknown.any() else viol
        if unknown.any() and known.max() <= tol:
            # Every evaluated scenario is satisfied: the unevaluated ones decide, exactly.
            rows = np.flatnonzero(unknown.any(axis=1))
            viol[rows] = screen.exact(idx[rows], sol)
            screen.record(idx[rows], sol, viol[rows])
            unknown = np.zeros_like(unknown)
            known = viol
        if idx.size == pool_mask.size:
            # Every scenario evaluated exactly at sol: if this ends generation, it is the
            # certificate pass already.
            screen.complete = (sol, viol)
        worst = float(known.max()) if known.size else -math.inf
        entry = {
            "round": rnd,
            "working_set": int(w.size),
            "working_lmis": int(mask.sum()),
            "gamma": sol.gamma,
            "checked": int(idx.size),
            "max_violation": worst,
            "not_evaluated": int(unknown.any(axis=1).sum()),
            "dropped": left,
            "solver_time": sol.solve_time,
        }
        if history is not None:
            history.append(entry)
        if progress is not None:
            progress(entry)
        if worst <= tol:
            return sol, working, solve_time, rnd
        new = _pick(known, idx, tol, add_per_round)
        new = new[~working[new[:, 0], new[:, 1]]]
        if new.size == 0:
            raise RuntimeError(
                f"constraint generation stalled in round {rnd}: the worst scenario violates by "
                f"{worst:.3g} > tol {tol:.1g} but is already in the working set (solver {solver} "
                "inaccurate?)"
            )
        working[new[:, 0], new[:, 1]] = True
        # This pass's (N, 3) arrays go before the next solve and pass, not after them.
        v = viol = known = unknown = None
    raise RuntimeError(f"constraint generation did not converge in {max_rounds} rounds")


def solve_constraint_generation(
    A: np.ndarray,
    B: np.ndarray,
    spec: ProgramSpec | None = None,
    *,
    solver: str = "clarabel",
    tol: float = 1e-7,
    n_initial: int | None = None,
    add_per_round: int = 10,
    max_rounds: int = 500,
    full_fraction: float = 0.25,
    drop_inactive: float | None = 5e-4,
    drop_near: float = math.inf,
    find_support: bool = True,
    support_rtol: float = 1e-5,
    seed: int = 0,
    chunk: int = DEFAULT_CHUNK,
    progress: Callable[[dict], None] | None = None,
    presolve: int | None = None,
    workers: int = 1,
) -> ConstraintGenerationResult:
    """The exact optimum of min gamma over all N scenarios (see the module docstring).

    ``tol`` (relative to max(1, mu)) is the largest LMI eigenvalue accepted as satisfied.
    ``n_initial`` random scenarios (default min(10, decision variables)) start the working set and
    up to ``add_per_round`` violated ones join per round: small SDPs, because the solver's time
    grows with the LMIs in the SDP and the support is small.
    ``drop_inactive`` removes working-set scenarios whose violation is below
    ``-drop_inactive * |gamma|`` at a full pass whose worst violation is at most
    ``drop_near * |gamma|`` (None keeps every scenario ever added; ``drop_near`` inf, the
    default: at any violation). Far from feasibility the small SDP's optimal face is wide and its
    inactive LMIs are what keep the solver's point near the full program's: dropping them there
    can let it jump away. ``FASTER_SETTINGS`` (5, 5 and 10) is faster and reaches the same
    optimum, but another point of its face when that face is flat in (P, Y): the gains the
    designs store would change (C^Delta's by 3.6 %), so it is not the default. Support
    scenarios are the active working-set scenarios whose removal lowers gamma* by more than
    ``support_rtol * |gamma*|``. For N > 4 ``presolve`` (None, the default: never), generation
    first runs on ``presolve`` random scenarios, whose working set then starts the run over all N
    (measured at 10^6 with 50 000: 7 rounds over all N instead of 8, a small gain, because the
    subsample's optimum is far from the full one). ``workers`` > 1: the support search's removals
    (independent of each other) run in this process and ``workers - 1`` worker processes; the
    same support, bit for bit. Raises RegionInfeasibleError when gamma* >= 0.
    """
    t_start = time.perf_counter()
    spec = ProgramSpec() if spec is None else spec
    A, B = check_batch(A, B)
    N = A.shape[0]
    scale = max(1.0, spec.mu)
    tol_abs = tol * scale
    d = n_decision(A.shape[1], B.shape[2])
    rng = np.random.default_rng(seed)
    n0 = min(N, min(d, 10) if n_initial is None else n_initial)
    if n0 < 1:
        raise ValueError(f"n_initial must be >= 1, got {n_initial}")
    if add_per_round < 1:
        raise ValueError(f"add_per_round must be >= 1, got {add_per_round}")
    if not drop_near > 0:
        raise ValueError(
            f"drop_near must be > 0 (a multiple of |gamma|; inf: drop at any violation), got {drop_near}"
        )
    workers = check_workers(workers)
    reason = spec.infeasible_by_construction()
    if reason is not None:
        raise RegionInfeasibleError(reason)
    working = np.zeros((N, len(REGION_LMIS)), dtype=bool)
    working[rng.choice(N, size=n0, replace=False)] = True  # the first scenarios with all LMIs
    screen = _Screen(A, B, spec, chunk)
    history: list[dict] = []
    everyone = np.ones(N, dtype=bool)
    common = dict(
        solver=solver,
        tol=tol_abs,
        add_per_round=add_per_round,
        max_rounds=max_rounds,
        full_fraction=full_fraction,
        drop_inactive=drop_inactive,
        drop_near=drop_near,
    )
    solve_time, rounds = 0.0, 0
    if presolve is not None and N > 4 * presolve:
        sub = np.zeros(N, dtype=bool)
        sub[rng.choice(N, size=presolve, replace=False)] = True
        sub[working.any(axis=1)] = True
        _, working, more_time, more_rounds = _generate(
            screen, sub, working, require_region=False, history=history, progress=progress, **common
        )
        solve_time += more_time
        rounds += more_rounds
    # Generate on the screen's bounds, then certify with one exact pass over all N at the final
    # point (the screen is only a bound); resume generation if that pass finds a violation.
    while True:
        sol, working, more_time, more_rounds = _generate(
            screen,
            everyone,
            working,
            require_region=False,
            history=history,
            progress=progress,
            **common,
        )
        solve_time += more_time
        rounds += more_rounds
        if screen.complete is not None and screen.complete[0] is sol:
            v = screen.complete[1]  # the last round's pass was complete and exact
        else:
            v = screen.exact(None, sol)
            screen.record(None, sol, v)
        if v.max() <= tol_abs:
            break
    if sol.gamma >= 0:
        # Re-solve on the working set with the diagnosis switched on, which names the region.
        w = np.flatnonzero(working.any(axis=1))
        solve_region_program(A[w], B[w], spec, solver=solver, require_region=True)
        raise RegionInfeasibleError(f"D-region infeasible: gamma* = {sol.gamma:.4g} >= 0")
    v_final = v
    certificate = float(v_final.max())
    per_lmi = {name: float(v_final[:, k].max()) for k, name in enumerate(REGION_LMIS)}

    support, support_gammas = [], []
    main_solve_time, main_passes = solve_time, screen.full_passes
    extra_sdps = 0
    t_support = time.perf_counter()
    if find_support:
        w = np.flatnonzero(working.any(axis=1))
        active = w[v_final[w].max(axis=1) >= -max(1e-5 * abs(sol.gamma), 10 * tol_abs)]
        threshold = sol.gamma - support_rtol * abs(sol.gamma)
        # The pairs nearest to active at z* outside the working set: the likely new blockers once a
        # support scenario is removed. With them in the first SDP, the segment bound below usually
        # settles the question at once.
        outside = np.where(working, -np.inf, v_final).ravel()
        if outside.size > NEAR_ACTIVE_LMIS:
            near = np.argpartition(-outside, NEAR_ACTIVE_LMIS)[:NEAR_ACTIVE_LMIS]
        else:
            near = np.arange(outside.size)
        near = near[np.isfinite(outside[near])]
        removal = _RemovalSearch(screen, sol, v_final, working, near, threshold, tol_abs, common)
        removal_workers = None
        if workers > 1 and active.size > 1:
            removal_workers = _RemovalWorkers(workers - 1, removal)
        try:
            for i, (bound, more_time, extra, evaluations) in _removals(
                removal, active.tolist(), removal_workers
            ):
                solve_time += more_time
                extra_sdps += extra
                screen.evaluations += evaluations
                if bound < threshold:
                    support.append(i)
                    support_gammas.append(bound)
        finally:
            if removal_workers is not None:
                removal_workers.close()
    return ConstraintGenerationResult(
        solution=sol,
        working_lmis=np.argwhere(working),
        support=np.array(support, dtype=np.int64),
        support_gammas=np.array(support_gammas),
        certificate=certificate,
        max_lmi_eigenvalues=per_lmi,
        n_scenarios=N,
        rounds=rounds,
        full_passes=main_passes,
        evaluations=screen.evaluations,
        solve_time=main_solve_time,
        total_time=time.perf_counter() - t_start,
        history=history,
        support_extra_sdps=extra_sdps,
        support_time=time.perf_counter() - t_support,
    )
