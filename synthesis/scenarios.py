"""Uncertainty sets Delta and Xi of the paper (Sec. IV-A/B) and samplers of (A, B) scenarios.

Delta (controller C^Delta): delta only, on a 46-point grid of [-4, 5] mm (0.2 mm steps), at the
design equilibrium: object at XO_EQ, fingers at q = IK(XO_EQ, delta) (the fingertips follow the
contact, so each scenario is a grasp), squeeze normal force F_N_NOMINAL.

Xi (controllers C^Xi): operating points at rest xi = (x_o*, tau*, delta), drawn as
  - object pose uniform on POSE_BOX: y in [36.5, 66.5] mm (the paper's range), x and theta over a
    box that strictly contains every pose whose grasp satisfies the joint box (so only the joint
    box truncates: checked in tests);
  - delta uniform on Delta;
  - tau* = equilibrium torques of that grasp for a squeeze normal force f_n uniform on
    NORMAL_FORCE_RANGE (``hand_dynamics.equilibrium_torques``: gravity compensation, if any, plus
    the squeeze in ker G(delta); the tangential/normal ratio is |delta|/(2 r0) <= 0.143, inside the
    friction cone for mu >= 0.143);
  - q* = IK(x_o*, delta), and the sample is kept only if q* lies in the paper's box Q_BOX.
The grasps form a 3-D set in the 4-D joint box, so rejection on q alone would accept nothing; this
scheme is uniform on the accepted poses, and ``acceptance_rate`` reports the kept fraction.

Nesting and reproducibility: proposals come in fixed chunks of CHUNK draws, chunk k seeded by
``SeedSequence(seed, spawn_key=(k,))``; accepted samples are kept in proposal order. The first N
samples of a batch therefore do not depend on the requested total.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import threading
from dataclasses import dataclass

import numpy as np
from robust_dexterity.models.checks import check_positive
from robust_dexterity.models.hand import XO_EQ, HandGeometry
from robust_dexterity.synthesis.cores import check_workers, ignore_sigint
from robust_dexterity.synthesis.grasp import DELTA_RANGE, check_delta
from robust_dexterity.synthesis.hand_dynamics import (
    DEFAULT_GEOMETRY,
    LOOP_NORMAL_FORCE,
    OperatingPoints,
    check_design_model,
    equilibrium_torques,
    implemented_law_forces,
    inverse_kinematics,
    linearize,
)

# Paper Sec. IV-B: joint operating box (rad) and object height range (m).
Q_BOX = (
    np.array([0.6632, 1.1170, 0.6632, 1.0472]),
    np.array([0.9250, 1.7453, 0.9250, 1.7453]),
)
Y_RANGE = (0.0365, 0.0665)
# Proposal box for the object pose (x m, y m, theta rad). x and theta are not given by the paper;
# with the default hand, accepted poses span x in [-39.4, 3.2] mm and theta in [-0.84, 0.75] rad.
POSE_BOX = (np.array([-0.050, Y_RANGE[0], -1.0]), np.array([0.015, Y_RANGE[1], 1.0]))
# Squeeze per contact. "implemented" design model: the loop's own nominal squeeze (0.2 N,
# systems.object_controller) on the Delta grid, and half to twice it over Xi (the cone QP raises
# it when the motion needs). "paper" (torques held): the 5 mN calibration that made the paper's
# region feasible for that model (docs/hand.md, "Calibration").
LOOP_SQUEEZE_RANGE = (0.5 * LOOP_NORMAL_FORCE, 2.0 * LOOP_NORMAL_FORCE)  # N
NORMAL_FORCE_RANGE = (0.0025, 0.01)  # N, Xi squeeze of the paper model (our calibration)
F_N_NOMINAL = 0.005  # N, design squeeze of the paper model (our calibration, docs/hand.md)
DEFAULT_SQUEEZE = {"implemented": LOOP_NORMAL_FORCE, "paper": F_N_NOMINAL}
DEFAULT_SQUEEZE_RANGE = {"implemented": LOOP_SQUEEZE_RANGE, "paper": NORMAL_FORCE_RANGE}
DEFAULT_DESIGN_MODEL = "implemented"
DELTA_GRID_SIZE = 46  # C^Delta: 46 grid points (Sec. IV-A)
CHUNK = 8192
KINDS = ("delta", "xi")


@dataclass(frozen=True)
class ScenarioBatch:
    """n scenarios: the linear models and the parameters that produced them. A lean batch
    (``lean=True`` in the samplers) keeps only A and B (what the program needs); the other
    arrays are then None."""

    kind: str
    A: np.ndarray  # (n, 6, 6)
    B: np.ndarray  # (n, 6, 3), with respect to the object-level input u
    V: np.ndarray | None  # (n, 6), offset of eq. (9) about x_eq = [XO_EQ, 0]
    q: np.ndarray | None  # (n, 4) rad, q_*
    x_o: np.ndarray | None  # (n, 3) m, m, rad, x_o*
    delta: np.ndarray | None  # (n,) m
    tau: np.ndarray | None  # (n, 4) N m, tau_eq = tau_* (implemented: the law's torque at u*)
    normal_force: np.ndarray | None  # (n,) N, squeeze that defines tau
    acceptance_rate: float  # accepted / proposed (1 for the Delta grid)
    seed: int | None
    design_model: str = DEFAULT_DESIGN_MODEL  # "implemented" (law (3)) or "paper" (tau held)

    def __len__(self) -> int:
        return self.A.shape[0]

    # The paper's names for the sampled parameters.
    @property
    def q_star(self) -> np.ndarray:
        return self.q

    @property
    def x_o_star(self) -> np.ndarray:
        return self.x_o

    @property
    def tau_eq(self) -> np.ndarray:
        return self.tau

    @property
    def operating_points(self) -> OperatingPoints:
        return OperatingPoints(self.x_o, self.tau, self.delta)


# The paper's units: translations (and delta) in mm, angles in rad, forces in N, moments in N mm.
PAPER_STATE_SCALE = np.array([1e3, 1e3, 1.0, 1e3, 1e3, 1.0])  # x_paper = T x_SI
PAPER_INPUT_SCALE = np.array([1.0, 1.0, 1e3])  # u_paper = S u_SI (F_x N, F_y N, M N mm)


def in_paper_units(a, b, v=None):
    """(T A T^-1, T B S^-1, T V) for SI models (any leading batch shape): the same linear system
    with the state in (mm, mm, rad, mm/s, mm/s, rad/s) and the input in (N, N, N mm). Pole
    locations, and so the D-region LMIs, do not change; only the conditioning does."""
    t, s = PAPER_STATE_SCALE, PAPER_INPUT_SCALE
    a_p = np.asarray(a) * t[:, None] / t[None, :]
    b_p = np.asarray(b) * t[:, None] / s[None, :]
    return (a_p, b_p) if v is None else (a_p, b_p, np.asarray(v) * t)


def _batch(kind, x_o, delta, f_n, rate, seed, geometry, design_model, lean=False):
    if design_model == "paper":
        q = inverse_kinematics(x_o, delta, geometry)
        tau = equilibrium_torques(x_o, delta, f_n, geometry)
        a, b, v = linearize(OperatingPoints(x_o, tau, delta), geometry)
    else:
        from robust_dexterity.synthesis import hand_dynamics_kernel  # Numba, compiled once

        a, b, v, u_star = hand_dynamics_kernel.linearize_implemented(x_o, delta, f_n, geometry)
        if lean:
            return ScenarioBatch(
                kind, a, b, None, None, None, None, None, None, rate, seed, design_model
            )
        q = inverse_kinematics(x_o, delta, geometry)
        tau = implemented_law_forces(q, u_star, f_n, geometry)[0]
    if lean:
        return ScenarioBatch(
            kind, a, b, None, None, None, None, None, None, rate, seed, design_model
        )
    return ScenarioBatch(kind, a, b, v, q, x_o, delta, tau, f_n, rate, seed, design_model)


def _check_squeeze(normal_force: float) -> float:
    return check_positive("normal_force", normal_force, "N")  # the squeeze per contact


def _check_squeeze_range(normal_force_range) -> tuple[float, float]:
    low, high = normal_force_range
    low = check_positive("normal_force_range low", low, "N")
    high = check_positive("normal_force_range high", high, "N")
    if low > high:
        raise ValueError(
            f"normal_force_range={normal_force_range!r} N must satisfy 0 < low <= high < inf"
        )
    return low, high


def delta_grid(
    n: int = DELTA_GRID_SIZE,
    geometry: HandGeometry = DEFAULT_GEOMETRY,
    normal_force: float | None = None,
    design_model: str = DEFAULT_DESIGN_MODEL,
):
    """The C^Delta scenarios: n evenly spaced delta in Delta at the design equilibrium (squeeze
    ``normal_force`` N per contact; default: the design model's, ``DEFAULT_SQUEEZE``)."""
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 2:
        raise ValueError(f"n={n!r} must be an integer >= 2 (the paper's grid has 46 points)")
    check_design_model(design_model)
    normal_force = DEFAULT_SQUEEZE[design_model] if normal_force is None else normal_force
    f_n = _check_squeeze(normal_force)
    delta = np.linspace(*DELTA_RANGE, n)
    x_o = np.tile(XO_EQ, (n, 1))
    return _batch("delta", x_o, delta, np.full(n, f_n), 1.0, None, geometry, design_model)


def in_joint_box(q) -> np.ndarray:
    q = np.asarray(q)
    return np.all((q >= Q_BOX[0]) & (q <= Q_BOX[1]), axis=-1) & ~np.isnan(q).any(axis=-1)


def _propose(seed: int, chunk: int, geometry, normal_force_range=NORMAL_FORCE_RANGE):
    """One chunk of proposals: poses, deltas, squeeze forces, and the acceptance mask."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(chunk,)))
    x_o = rng.uniform(POSE_BOX[0], POSE_BOX[1], size=(CHUNK, 3))
    delta = rng.uniform(*DELTA_RANGE, size=CHUNK)
    f_n = rng.uniform(*normal_force_range, size=CHUNK)
    # in_joint_box(inverse_kinematics(x_o, delta, geometry, check=False)), compiled: bit for bit.
    from robust_dexterity.synthesis.hand_dynamics_kernel import proposals_in_joint_box

    return x_o, delta, f_n, proposals_in_joint_box(x_o, delta, Q_BOX, geometry)


def _accepted_chunk(seed, chunk, geometry, f_n_range, design_model, lean, names, limit=None):
    """Chunk ``chunk``'s accepted scenarios (the first ``limit`` of them if given): (fields by
    name, accepted count, proposals used). A module function, so a worker process can run it."""
    x_o, delta, f_n, keep = _propose(seed, chunk, geometry, f_n_range)
    take = np.flatnonzero(keep)
    used = CHUNK
    if limit is not None and take.size > limit:
        take = take[:limit]
        used = int(take[-1]) + 1 if take.size else 0
    if not take.size:
        return {}, 0, used
    part = _batch("xi", x_o[take], delta[take], f_n[take], 0.0, seed, geometry, design_model, lean)
    return {name: getattr(part, name) for name in names}, int(take.size), used


# The calling process works ahead of a busy worker by at most this many chunks (held in memory),
# and computes the workers' first chunks itself while they start (unless False).
MAX_CHUNKS_AHEAD = 128
COMPUTE_WHILE_WORKERS_START = True
# A worker process starts only for at least this many scenarios per process: its start (a fresh
# interpreter importing numpy, Drake and the compiled kernels, about 1 s of a core) is longer
# than computing fewer (about 2.5 us per scenario).
SCENARIOS_PER_WORKER = 200_000


def _pooled_chunks(seed, geometry, f_n_range, design_model, lean, names, workers):
    """Every chunk's (fields, accepted, proposals) in chunk order, computed by the calling process
    and ``workers - 1`` worker processes (the same numbers as in one process: each chunk is
    computed alone, from its own seed). Chunks are handed out in order to whoever is free; the
    calling process does not wait for a worker's chunk while it can compute a later one (up to
    ``MAX_CHUNKS_AHEAD``), and computes the workers' chunks itself until they have started, so the
    workers' start (a fresh interpreter importing numpy and this package) costs nothing."""
    rest = (geometry, f_n_range, design_model, lean, names)
    context = multiprocessing.get_context("spawn")  # a fork could copy a held lock of Drake's
    pool = concurrent.futures.ProcessPoolExecutor(
        workers - 1, mp_context=context, initializer=ignore_sigint
    )
    queued = 2 * (workers - 1)  # chunks waiting at the workers
    claimed = 0  # chunks 0 .. claimed - 1 are handed out
    at_workers: dict[int, concurrent.futures.Future] = {}
    done_here: dict[int, tuple] = {}
    started = threading.Event()  # a worker has finished a chunk (even one computed here too)

    def finished(future) -> None:
        if not future.cancelled():
            started.set()

    try:
        wanted = 0
        while True:
            while len(at_workers) < queued:
                at_workers[claimed] = pool.submit(_accepted_chunk, seed, claimed, *rest)
                at_workers[claimed].add_done_callback(finished)
                claimed += 1
            if wanted in done_here:
                yield done_here.pop(wanted)
            elif wanted in at_workers and not started.is_set() and COMPUTE_WHILE_WORKERS_START:
                # The workers are still starting: compute it here (their copy is cancelled, or
                # dropped if it is already queued at a worker).
                at_workers.pop(wanted).cancel()
                done_here[wanted] = _accepted_chunk(seed, wanted, *rest)
                continue
            elif wanted in at_workers and (
                at_workers[wanted].done() or len(done_here) >= MAX_CHUNKS_AHEAD
            ):
                yield at_workers.pop(wanted).result()
            else:
                done_here[claimed] = _accepted_chunk(seed, claimed, *rest)
                claimed += 1
                continue
            wanted += 1
    finally:
        # Not waited for, and not terminated: a worker killed while sending a chunk (hundreds of
        # kB) would leave the pool's reader thread, and so the interpreter's exit, waiting.
        pool.shutdown(wait=False, cancel_futures=True)


def sample_scenarios(
    kind: str,
    n: int,
    seed: int = 0,
    geometry: HandGeometry = DEFAULT_GEOMETRY,
    *,
    progress: bool = False,
    normal_force: float | None = None,
    normal_force_range: tuple[float, float] | None = None,
    design_model: str = DEFAULT_DESIGN_MODEL,
    lean: bool = False,
    workers: int = 1,
) -> ScenarioBatch:
    """n i.i.d. scenarios of Delta ("delta": delta uniform at the design equilibrium, squeeze
    ``normal_force``) or of Xi ("xi": see the module docstring, squeeze uniform on
    ``normal_force_range``); reproducible by ``seed`` and nested in n. Squeezes default to the
    design model's (``DEFAULT_SQUEEZE``, ``DEFAULT_SQUEEZE_RANGE``). ``lean`` keeps only A, B.
    ``workers`` > 1: Xi's chunks are computed in up to that many processes, this one included,
    with at least ``SCENARIOS_PER_WORKER`` scenarios each (the same scenarios, bit for bit)."""
    check_design_model(design_model)
    if normal_force is None:
        normal_force = DEFAULT_SQUEEZE[design_model]
    if normal_force_range is None:
        normal_force_range = DEFAULT_SQUEEZE_RANGE[design_model]
    if kind not in KINDS:
        raise ValueError(f"kind={kind!r}; valid kinds are {KINDS}")
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ValueError(f"n={n!r} must be a positive integer")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed={seed!r} must be a non-negative integer")
    f_n_design = _check_squeeze(normal_force)
    f_n_range = _check_squeeze_range(normal_force_range)
    if kind == "delta":
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0,)))
        # One draw per sample in order: the first N do not depend on n.
        delta = check_delta(rng.uniform(*DELTA_RANGE, size=n))
        x_o = np.tile(XO_EQ, (n, 1))
        return _batch(
            kind, x_o, delta, np.full(n, f_n_design), 1.0, seed, geometry, design_model, lean
        )

    names = ("A", "B") if lean else ("A", "B", "V", "q", "x_o", "delta", "tau", "normal_force")
    workers = check_workers(workers)
    shapes = {"A": (6, 6), "B": (6, 3), "V": (6,), "q": (4,), "x_o": (3,), "tau": (4,)}
    out = {name: np.empty((n, *shapes.get(name, ()))) for name in names}
    proposed, accepted = 0, 0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc="sampling Xi", unit="scenario", leave=False)
    rest = (geometry, f_n_range, design_model, lean, names)
    processes = min(workers, max(1, n // SCENARIOS_PER_WORKER))
    pooled = _pooled_chunks(seed, *rest, processes) if processes > 1 else None
    chunk = 0
    try:
        while accepted < n:
            if pooled is None:
                fields, count, used = _accepted_chunk(seed, chunk, *rest, limit=n - accepted)
            else:
                fields, count, used = next(pooled)
                if accepted + count > n:
                    # The last chunk: only the scenarios still needed, as one process computes
                    # them (a batch's size must not change the numbers).
                    fields, count, used = _accepted_chunk(seed, chunk, *rest, limit=n - accepted)
            for name in names if count else ():
                out[name][accepted : accepted + count] = fields[name]
            proposed += used
            accepted += count
            chunk += 1
            if bar is not None:
                bar.update(count)
            if chunk > 10_000 and accepted == 0:
                raise RuntimeError("Xi sampler accepted nothing in 10^4 chunks: check the geometry")
    finally:
        if pooled is not None:
            pooled.close()
    if bar is not None:
        bar.close()
    fields = {name: out.get(name) for name in shapes.keys() | {"delta", "normal_force"}}
    return ScenarioBatch(
        kind="xi",
        acceptance_rate=accepted / proposed,
        seed=seed,
        design_model=design_model,
        **fields,
    )
