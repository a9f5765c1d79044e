"""The hot path of ``acceleration_bounds`` (one state of n joints: the compiled loop of
``synthesis.viability_kernel``) returns bit for bit what the reference formulation returns.

The reference, ``_reference_acceleration_bounds``, is the plain stacked formulation of Alg. 3 + 4
(``_effective_upper``, the kernel test, the conflict resolution); the hot path performs the same
floating-point operations in the same order. The oracle is recorded at test time on about 20000
states per method: inside and outside the kernel, on its boundary and corners, at q == q_max and
q == q_min, v == 0 (both signs of zero), tiny gaps and velocities, far outside, with w_max = 0 and
w_max > 0, on Baxter's limits and on random asymmetric limit sets, at several dt.
"""

from __future__ import annotations

import sys
import threading
import warnings

import numpy as np
import pytest
from robust_dexterity.models.baxter import baxter_arm_limits
from robust_dexterity.synthesis.viability import (
    KERNEL_TOLERANCE,
    METHODS,
    JointLimits,
    _reference_acceleration_bounds,
    acceleration_bounds,
    discrete_time_condition,
    is_viable,
)


def bits(x) -> np.ndarray:
    """The IEEE bit patterns (so -0.0 differs from 0.0 and equality is bitwise)."""
    return np.ascontiguousarray(x, dtype=float).view(np.int64)


def admissible_w(limits: JointLimits, dt: float, fraction: float) -> np.ndarray:
    ratio = np.maximum(discrete_time_condition(limits, dt).admissible_ratio, 0.0)
    return fraction * ratio * limits.a_max * (1.0 - 1e-9)


def random_limits(rng: np.random.Generator, n: int, dt: float) -> JointLimits:
    """Asymmetric limits that satisfy the discrete-time condition with room for some w_max."""
    a_max = rng.uniform(1.0, 40.0, n)
    span = a_max * dt**2 * (1.2 + 10.0 ** rng.uniform(-1.0, 3.0, n))
    q_min = rng.uniform(-3.0, 0.5, n)
    return JointLimits(q_min, q_min + span, dt * a_max * rng.uniform(1.5, 30.0, n), a_max)


def states(rng: np.random.Generator, limits: JointLimits, w_max, count: int):
    """``count`` rows of (q, v): a mix of every kind of state the bounds distinguish. Half the
    rows have every joint in the kernel (or its tolerance band), the common case in a loop."""
    n = limits.n_joints
    shape = (count, n)
    span = limits.q_max - limits.q_min
    braking = 2.0 * (limits.a_max - np.broadcast_to(w_max, (n,)))
    kernel_row = rng.random((count, 1)) < 0.5
    kind = np.where(kernel_row, rng.choice([0, 1, 2, 3, 4, 7], shape), rng.integers(0, 8, shape))
    s = rng.uniform(0.0, 1.0, shape)
    s = np.where(kind == 1, 0.0, s)
    s = np.where(kind == 2, 1.0, s)
    s = np.where(kind == 3, 10.0 ** rng.uniform(-16.0, -3.0, shape), s)
    s = np.where(kind == 4, 1.0 - 10.0 ** rng.uniform(-16.0, -3.0, shape), s)
    s = np.where(kind == 5, rng.uniform(-0.3, 1.3, shape), s)  # also outside the range
    q = limits.q_min + s * span
    q = np.where(kind == 1, limits.q_min, np.where(kind == 2, limits.q_max, q))
    q = np.where(kind == 6, rng.uniform(-1e3, 1e3, shape), q)  # far outside
    q = np.where(kind == 7, limits.q_max + rng.uniform(-1e-9, 1e-9, shape), q)  # tolerance band
    gap_up = np.maximum(limits.q_max - q, 0.0)
    gap_down = np.maximum(q - limits.q_min, 0.0)
    v_up = np.minimum(limits.v_max, np.sqrt(braking * gap_up))
    v_down = -np.minimum(limits.v_max, np.sqrt(braking * gap_down))
    choice = np.where(kernel_row, rng.choice([0, 1, 2, 3, 4, 6], shape), rng.integers(0, 9, shape))
    t = rng.uniform(0.0, 1.0, shape)
    v = v_down + t * (v_up - v_down)  # inside the kernel
    v = np.where(choice == 1, v_up, v)  # on its boundary
    v = np.where(choice == 2, v_down, v)
    v = np.where(choice == 3, 0.0, v)
    v = np.where(choice == 4, -0.0, v)
    v = np.where(
        choice == 5, rng.choice([-1.0, 1.0], shape) * 10.0 ** rng.uniform(-14, -3, shape), v
    )
    v = np.where(choice == 6, v_up * (1.0 + rng.uniform(-1e-12, 1e-12, shape)), v)
    v = np.where(choice == 7, rng.uniform(-2.0, 2.0, shape) * limits.v_max, v)  # often outside
    v = np.where(choice == 8, rng.choice([-1.0, 1.0], shape) * limits.v_max, v)
    return q, v


def cases():
    """(name, limits, dt, w_max): Baxter, the single-joint study, random asymmetric sets."""
    rng = np.random.default_rng(20261212)
    baxter = JointLimits.from_limits(baxter_arm_limits())
    study = JointLimits(-2.0, 2.0, 5.0, 10.0)
    three = JointLimits([-2.0, -1.0, -0.5], [2.0, 1.5, 0.5], [5.0, 3.0, 2.0], [10.0, 20.0, 15.0])
    out = [
        ("baxter, w 0", baxter, 0.05, 0.0),
        ("baxter, w admissible", baxter, 0.05, admissible_w(baxter, 0.05, 1.0)),
        ("baxter, w half, dt 10 ms", baxter, 0.01, admissible_w(baxter, 0.01, 0.5)),
        ("study, w a_max / 3", study, 0.1, 10.0 / 3.0),
        ("study, w 0", study, 0.1, 0.0),
        ("three joints", three, 0.05, three.a_max / 4.0),
    ]
    for k, dt in enumerate((0.002, 0.02, 0.1)):
        limits = random_limits(rng, 14 if k != 1 else 5, dt)
        out.append((f"random, dt {dt}", limits, dt, admissible_w(limits, dt, rng.uniform(0, 1))))
    return out


CASES = cases()
STATES_PER_CASE = 2400  # x 9 cases: about 21600 states per method


@pytest.mark.parametrize("method", METHODS)
def test_hot_path_equals_the_reference_bit_for_bit(method):
    rng = np.random.default_rng(7)
    for name, limits, dt, w_max in CASES:
        q, v = states(rng, limits, w_max, STATES_PER_CASE)
        # The oracle: the reference on the whole batch (elementwise, so row k of the batch is the
        # reference at state k; checked on a few rows below).
        ref_lb, ref_ub = _reference_acceleration_bounds(q, v, limits, dt, w_max, method)
        lb = np.empty_like(q)
        ub = np.empty_like(q)
        for k in range(len(q)):
            lb[k], ub[k] = acceleration_bounds(q[k], v[k], limits, dt, w_max, method)
        for k in range(0, len(q), 400):
            row = _reference_acceleration_bounds(q[k], v[k], limits, dt, w_max, method)
            assert np.array_equal(bits(row[0]), bits(ref_lb[k]))
            assert np.array_equal(bits(row[1]), bits(ref_ub[k]))
        bad = np.flatnonzero(np.any((bits(lb) != bits(ref_lb)) | (bits(ub) != bits(ref_ub)), 1))
        assert bad.size == 0, (
            f"{name}, {method}: {bad.size} states differ, first q = {q[bad[0]].tolist()}, "
            f"v = {v[bad[0]].tolist()}: lb {lb[bad[0]]} vs {ref_lb[bad[0]]}, "
            f"ub {ub[bad[0]]} vs {ref_ub[bad[0]]}"
        )
        # The mix covers both branches: rows with every joint in the kernel, and rows with some
        # joints outside it (Alg. 4).
        viable = is_viable(q, v, limits, w_max if method == "robust" else 0.0, KERNEL_TOLERANCE)
        assert 0.3 < viable.all(axis=1).mean() < 0.95, name
        assert 0.05 < (~viable).mean(), name


def test_scalar_and_one_joint_inputs_take_the_same_values():
    limits = JointLimits(-2.0, 2.0, 5.0, 10.0)
    for q, v in [(2.0, 0.0), (1.9, 3.0), (0.3, -1.0), (-2.0, -0.0), (2.0 + 5e-10, 1e-12)]:
        for method in METHODS:
            got = acceleration_bounds(q, v, limits, 0.1, 2.0, method)
            ref = _reference_acceleration_bounds(q, v, limits, 0.1, 2.0, method)
            assert got[0].shape == got[1].shape == (1,)
            assert np.array_equal(bits(got), bits(ref)), (q, v, method)
    baxter = JointLimits.from_limits(baxter_arm_limits())
    w = admissible_w(baxter, 0.05, 0.7)
    for q, v in [(0.0, 0.0), (0.1, np.linspace(-1, 1, 14)), (np.linspace(-1, 1, 14), 0.2)]:
        got = acceleration_bounds(q, v, baxter, 0.05, w)
        assert got[0].shape == (14,)
        assert np.array_equal(
            bits(got), bits(_reference_acceleration_bounds(q, v, baxter, 0.05, w))
        )


def test_results_are_fresh_arrays():
    """What the hot path returns must not be overwritten by the next call (it once worked in
    preallocated buffers; a regression to shared buffers would fail here)."""
    limits = JointLimits.from_limits(baxter_arm_limits())
    w = admissible_w(limits, 0.05, 1.0)
    q0 = 0.5 * (limits.q_min + limits.q_max)
    first = acceleration_bounds(q0, np.zeros(14), limits, 0.05, w)
    kept = [a.copy() for a in first]
    acceleration_bounds(limits.q_max, 0.5 * limits.v_max, limits, 0.05, w)
    acceleration_bounds(q0 + 0.1, -0.3 * limits.v_max, limits, 0.05, w)
    assert np.array_equal(first[0], kept[0]) and np.array_equal(first[1], kept[1])
    assert not np.shares_memory(first[0], first[1])


def test_threads_do_not_share_buffers():
    """Four threads evaluating the same (limits, dt, w_max) at once get the reference values."""
    limits = JointLimits.from_limits(baxter_arm_limits())
    w = admissible_w(limits, 0.05, 1.0)
    rng = np.random.default_rng(3)
    q, v = states(rng, limits, w, 600)
    ref_lb, ref_ub = _reference_acceleration_bounds(q, v, limits, 0.05, w)
    errors = []

    def work(offset):
        for rep in range(3):
            for k in range(offset, len(q), 4):
                lb, ub = acceleration_bounds(q[k], v[k], limits, 0.05, w)
                if not (np.array_equal(lb, ref_lb[k]) and np.array_equal(ub, ref_ub[k])):
                    errors.append((offset, rep, k))

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads often, also in the middle of a call
    try:
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    finally:
        sys.setswitchinterval(interval)
    assert not errors, errors[:5]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_state_is_a_value_error_without_warnings(bad):
    limits = JointLimits.from_limits(baxter_arm_limits())
    w = admissible_w(limits, 0.05, 0.5)
    for which in ("q", "v"):
        q = np.zeros(14)
        v = np.zeros(14)
        (q if which == "q" else v)[5] = bad
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(ValueError, match="state must be finite"):
                acceleration_bounds(q, v, limits, 0.05, w)
