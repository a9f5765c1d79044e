"""Properties of the robust viability bounds (thesis chapter 2): safety, tightness, feasibility,
recovery, symmetry, the discrete-time condition and input validation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from robust_dexterity.synthesis.viability import (
    METHODS,
    JointLimits,
    acceleration_bounds,
    check_discrete_time_condition,
    discrete_time_condition,
    disturbance,
    escape_acceleration,
    escape_rollout,
    is_viable,
    max_position_within_step,
    min_position_within_step,
    step_double_integrator,
    upper_bound_terms,
)

TOL = 1e-9  # rad, rad/s: rounding allowance for "inside a bound"


def conflict_tolerance(q, limits):
    """Rounding allowance for ``lb <= ub`` of Alg. 3 before any resolution. Next to a bound the
    terms ``-v^2 / (2 (q_max - q))`` amplify the rounding of ``q_max - q`` (relative error
    ``ulp(q) / (q_max - q)``); trajectories riding the kernel boundary into a corner reach gaps
    of 1e-10 rad and below, so the allowance grows like the condition number."""
    q = np.asarray(q, dtype=float)
    gap = np.maximum(np.minimum(limits.q_max - q, q - limits.q_min), 1e-300)
    scale = np.abs(q) + np.abs(limits.q_max) + np.abs(limits.q_min)
    return limits.a_max * (1e-9 + 16.0 * np.finfo(float).eps * scale / gap)


def cases(n: int):
    """Hypothesis settings: ``n`` examples, no per-example deadline (numpy batches)."""
    return settings(max_examples=n, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def random_joints(rng: np.random.Generator, n: int, dt: float):
    """``n`` joints with random limits and a disturbance bound inside the (corrected) admissible
    range, a third of them exactly at its edge; returns (limits, w_max)."""
    a_max = rng.uniform(1.0, 50.0, n)
    # Position range from just above the discrete-time minimum a_max dt^2 to 1000 times it.
    span = a_max * dt**2 * (1.0 + 10.0 ** rng.uniform(-2.0, 3.0, n))
    alpha_position = (span - a_max * dt**2) / (span + a_max * dt**2)
    fraction = rng.uniform(0.0, 1.0, n)
    fraction[rng.random(n) < 0.35] = 1.0
    w_max = fraction * a_max * np.minimum(alpha_position, 1.0 / 3.0) * (1.0 - 1e-6)
    v_max = dt * (a_max + w_max) * (1.0 + 10.0 ** rng.uniform(-6.0, 1.5, n))
    q_min = rng.uniform(-3.0, 1.0, n)
    return JointLimits(q_min, q_min + span, v_max, a_max), w_max


def random_viable_states(rng, limits: JointLimits, w_max, shape=None):
    """States of the robust kernel (2.7), often exactly on its boundary or corners."""
    n = limits.n_joints
    shape = (n,) if shape is None else (*shape, n)
    s = rng.uniform(0.0, 1.0, shape)
    s[rng.random(shape) < 0.15] = 0.0
    s[rng.random(shape) < 0.15] = 1.0
    near_min = rng.random(shape) < 0.1
    s = np.where(near_min, rng.uniform(0.0, 1e-6, shape), s)
    near_max = rng.random(shape) < 0.1
    s = np.where(near_max, 1.0 - rng.uniform(0.0, 1e-6, shape), s)
    q = np.minimum(limits.q_min + s * (limits.q_max - limits.q_min), limits.q_max)
    braking = 2.0 * (limits.a_max - w_max)
    v_up = np.minimum(limits.v_max, np.sqrt(braking * (limits.q_max - q)))
    v_down = -np.minimum(limits.v_max, np.sqrt(braking * (q - limits.q_min)))
    t = rng.uniform(0.0, 1.0, shape)
    t[rng.random(shape) < 0.25] = 0.0
    t[rng.random(shape) < 0.25] = 1.0
    return q, v_down + t * (v_up - v_down)


def raw_bounds(q, v, limits, dt, w_max):
    """Alg. 3 before any conflict resolution: the upper side and the mirrored lower side, each
    kept inside the actuator range (on the exact kernel ub >= -a_max; at q == q_max with a
    rounding-sized v > 0 the position term is -inf)."""
    ub = upper_bound_terms(q, v, limits, dt, w_max).combined()
    lb = -upper_bound_terms(-q, -v, limits.mirrored(), dt, w_max).combined()
    return np.minimum(lb, limits.a_max), np.maximum(ub, -limits.a_max)


def step_is_safe(q, v, a, limits, dt, w_max, tol=TOL):
    """Inside the position bounds at every instant of the step, velocity bounds at its end
    (velocity is linear in time), next state in the robust kernel."""
    q_next, v_next = step_double_integrator(q, v, a, dt)
    top = max_position_within_step(q, v, a, dt)
    bottom = min_position_within_step(q, v, a, dt)
    return (
        (top <= limits.q_max + tol)
        & (bottom >= limits.q_min - tol)
        & (np.abs(v_next) <= limits.v_max + tol)
        & is_viable(q_next, v_next, limits, w_max, tol=tol)
    )


# ------------------------------------------------------------------------------------------------
# Safety
# ------------------------------------------------------------------------------------------------


@cases(120)
@given(
    seed=st.integers(0, 2**32 - 1),
    dt=st.sampled_from([0.002, 0.01, 0.05, 0.1]) | st.floats(0.002, 0.1),
    command=st.sampled_from(["upper", "lower", "random", "bang"]),
    push=st.sampled_from(["random", "max", "min", "sign", "against", "alternate"]),
)
def test_robust_bounds_keep_every_trajectory_safe(seed, dt, command, push):
    """32 joints x 300 steps per example: any command in [lb, ub], any disturbance sequence in
    [-w_max, w_max] (uniform, both extremes, velocity-sign adversary, its opposite, alternating)
    keeps position (at every instant), velocity and the robust kernel at every step."""
    rng = np.random.default_rng(seed)
    limits, w_max = random_joints(rng, 32, dt)
    q, v = random_viable_states(rng, limits, w_max)
    assert np.all(is_viable(q, v, limits, w_max, tol=TOL))
    for k in range(300):
        lb, ub = acceleration_bounds(q, v, limits, dt, w_max)
        raw_lb, raw_ub = raw_bounds(q, v, limits, dt, w_max)
        assert np.all(raw_lb <= raw_ub + conflict_tolerance(q, limits)), "conflict on the kernel"
        assert np.all((-limits.a_max <= lb) & (lb <= ub) & (ub <= limits.a_max))
        if command == "upper":
            u = ub
        elif command == "lower":
            u = lb
        elif command == "random":
            u = lb + rng.uniform(0.0, 1.0, lb.shape) * (ub - lb)
        else:
            u = np.where(rng.random(lb.shape) < 0.5, lb, ub)
        if push == "against":
            w = -disturbance("sign", w_max, v)
        elif push == "alternate":
            w = w_max * (1.0 if k % 2 else -1.0)
        else:
            w = disturbance(push, w_max, v, rng)
        safe = step_is_safe(q, v, u + w, limits, dt, w_max)
        assert np.all(safe), f"step {k}: unsafe joints {np.flatnonzero(~safe)}"
        q, v = step_double_integrator(q, v, u + w, dt)


@cases(3000)
@given(
    a_max=st.floats(1.0, 50.0),
    dt=st.floats(0.002, 0.1),
    span_factor=st.floats(1.01, 1000.0),
    w_fraction=st.floats(0.0, 1.0),
    v_factor=st.floats(1.0, 30.0),
    s=st.floats(0.0, 1.0),
    t=st.floats(0.0, 1.0),
    u_fraction=st.floats(0.0, 1.0),
    w_unit=st.floats(-1.0, 1.0) | st.sampled_from([-1.0, 1.0]),
)
def test_one_step_from_any_viable_state(
    a_max, dt, span_factor, w_fraction, v_factor, s, t, u_fraction, w_unit
):
    """One joint, one step, every parameter drawn by hypothesis (shrinks to a readable case)."""
    span = a_max * dt**2 * span_factor
    alpha = (span - a_max * dt**2) / (span + a_max * dt**2)
    w_max = w_fraction * a_max * min(alpha, 1.0 / 3.0) * (1.0 - 1e-6)
    limits = JointLimits(-0.5 * span, 0.5 * span, dt * (a_max + w_max) * v_factor, a_max)
    q = min(limits.q_min[0] + s * span, limits.q_max[0])
    braking = 2.0 * (a_max - w_max)
    v_up = min(limits.v_max[0], np.sqrt(braking * (limits.q_max[0] - q)))
    v_down = -min(limits.v_max[0], np.sqrt(braking * (q - limits.q_min[0])))
    v = v_down + t * (v_up - v_down)
    lb, ub = acceleration_bounds(q, v, limits, dt, w_max)
    raw_lb, raw_ub = raw_bounds(np.array([q]), np.array([v]), limits, dt, w_max)
    assert raw_lb[0] <= raw_ub[0] + conflict_tolerance(q, limits)[0]
    u = lb + u_fraction * (ub - lb)
    assert np.all(step_is_safe(q, v, u + w_unit * w_max, limits, dt, w_max))


def test_single_joint_study_limits_are_admissible():
    """Section 2.4.1 (q in [-2, 2], v_max 5, a_max 10, dt 0.1) with w_max = a_max / 3."""
    limits = JointLimits(-2.0, 2.0, 5.0, 10.0)
    check_discrete_time_condition(limits, 0.1, 10.0 / 3.0)
    condition = discrete_time_condition(limits, 0.1, 10.0 / 3.0)
    assert condition.binding == ("one third",)
    assert condition.satisfied.all()


# ------------------------------------------------------------------------------------------------
# Tightness
# ------------------------------------------------------------------------------------------------


@cases(150)
@given(seed=st.integers(0, 2**32 - 1), dt=st.floats(0.005, 0.1))
def test_bounds_are_tight(seed, dt):
    """Wherever ub < a_max (resp. lb > -a_max), ub + eps (lb - eps) lets an extreme disturbance
    leave the position bounds within the step, the velocity bounds, or the robust kernel.
    Every one of the 64 joints per example counts; at least a third are active."""
    rng = np.random.default_rng(seed)
    limits, w_max = random_joints(rng, 64, dt)
    q, v = random_viable_states(rng, limits, w_max)
    lb, ub = acceleration_bounds(q, v, limits, dt, w_max)
    # Within 1e-7 rad of a bound the excess caused by eps (about gap * eps / a_max) falls below
    # the resolution of double precision, so those states cannot show it.
    resolvable = np.minimum(limits.q_max - q, q - limits.q_min) > 1e-7
    eps = 1e-5 * (1.0 + np.abs(ub))
    active = (ub < limits.a_max - 2 * eps) & resolvable
    unsafe = np.zeros_like(active)
    for w in (w_max, -w_max):
        unsafe |= ~step_is_safe(q, v, ub + eps + w, limits, dt, w_max, tol=0.0)
    assert np.all(unsafe[active]), f"ub not tight at joints {np.flatnonzero(active & ~unsafe)}"
    assert active.sum() >= 8
    eps = 1e-5 * (1.0 + np.abs(lb))
    active = (lb > -limits.a_max + 2 * eps) & resolvable
    unsafe = np.zeros_like(active)
    for w in (w_max, -w_max):
        unsafe |= ~step_is_safe(q, v, lb - eps + w, limits, dt, w_max, tol=0.0)
    assert np.all(unsafe[active]), f"lb not tight at joints {np.flatnonzero(active & ~unsafe)}"


@cases(100)
@given(seed=st.integers(0, 2**32 - 1), dt=st.floats(0.005, 0.1))
def test_bounds_are_exactly_the_one_step_safe_set(seed, dt):
    """On a grid of commands over [-a_max, a_max]: a command survives both extreme disturbances
    (hence every disturbance: all constraints are monotone in u + w) if and only if it lies in
    [lb, ub]. So the safe set is an interval and the bounds are its ends, not just inside it."""
    rng = np.random.default_rng(seed)
    limits, w_max = random_joints(rng, 32, dt)
    q, v = random_viable_states(rng, limits, w_max)
    resolvable = np.minimum(limits.q_max - q, q - limits.q_min) > 1e-7
    lb, ub = acceleration_bounds(q, v, limits, dt, w_max)
    u = np.linspace(-1.0, 1.0, 201)[:, None] * limits.a_max
    safe = step_is_safe(q, v, u + w_max, limits, dt, w_max, tol=0.0) & step_is_safe(
        q, v, u - w_max, limits, dt, w_max, tol=0.0
    )
    margin = 1e-6 * (1.0 + np.abs(u))
    inside = (u >= lb + margin) & (u <= ub - margin)
    outside = (u < lb - margin) | (u > ub + margin)
    inside &= resolvable
    outside &= resolvable
    assert inside.sum() > 100 and outside.sum() > 100
    assert np.all(safe[inside]), "a command inside [lb, ub] is unsafe"
    assert not np.any(safe[outside]), "a safe command outside [lb, ub]: the bounds are not tight"


# ------------------------------------------------------------------------------------------------
# Feasibility and the discrete-time condition
# ------------------------------------------------------------------------------------------------


def test_lb_le_ub_densely_near_the_corners():
    """Dense grid hugging the kernel's corners (q_max, 0+) and (q_min, 0-), where the discrete-time
    condition binds, with w_max exactly at the (corrected) admissible ratio."""
    for span, a_max, v_max, dt in [
        (4.0, 10.0, 5.0, 0.1),
        (1.0, 10.0, 100.0, 0.1),
        (0.2, 10, 9, 0.1),
    ]:
        limits = JointLimits(-span / 2, span / 2, v_max, a_max)
        w_max = a_max * discrete_time_condition(limits, dt).admissible_ratio[0] * (1 - 1e-6)
        braking = 2.0 * (a_max - w_max)
        gap = np.concatenate([np.logspace(-12, np.log10(span), 4000), [0.0]])
        for q in (limits.q_max - gap, limits.q_min + gap):
            q = np.clip(q, limits.q_min, limits.q_max)
            v_up = np.minimum(v_max, np.sqrt(braking * (limits.q_max - q)))
            v_down = -np.minimum(v_max, np.sqrt(braking * (q - limits.q_min)))
            for v in (v_up, v_down, 0.5 * (v_up + v_down)):
                lb, ub = raw_bounds(q[:, None], v[:, None], limits, dt, w_max)
                assert np.all(lb <= ub + conflict_tolerance(q, limits)[:, None])


def test_discrete_time_example_2_29():
    """(2.29)-(2.31): q in [-0.1, 0.1], dt 0.1, a_max 10 gives alpha_1 = 0.382, alpha_2 = 2.618."""
    condition = discrete_time_condition(JointLimits(-0.1, 0.1, 1e3, 10.0), 0.1)
    assert condition.alpha_1[0] == pytest.approx((3 - np.sqrt(5)) / 2, abs=1e-12)
    assert round(float(condition.alpha_1[0]), 3) == 0.382
    assert round(float(condition.alpha_2[0]), 3) == 2.618
    assert condition.alpha_3[0] == pytest.approx(1e3 / 1.0 - 1.0)  # (2.27)
    # The thesis' admissible range [0, min(alpha_1, 1/3)] = [0, 1/3]; the corrected position
    # condition gives exactly 1/3 here too.
    assert condition.admissible_ratio_thesis[0] == pytest.approx(1.0 / 3.0)
    assert condition.alpha_position[0] == pytest.approx(1.0 / 3.0)


def test_printed_condition_2_17_is_not_sufficient():
    """Between the corrected position bound and the thesis' alpha_1 the kernel is not robustly
    invariant: near the corner (q_min, 0-) no command in [-a_max, a_max] survives both extreme
    disturbances. This is why the check uses 2 w^2 / (a_max - w), not w^2 / (a_max - w)."""
    limits = JointLimits(-0.075, 0.075, 100.0, 10.0)
    dt = 0.1
    condition = discrete_time_condition(limits, dt)
    alpha = 0.5 * (condition.alpha_position[0] + condition.alpha_1[0])
    assert condition.alpha_position[0] < alpha < condition.admissible_ratio_thesis[0]
    w_max = alpha * limits.a_max[0]
    with pytest.raises(ValueError, match="2 w_max"):
        check_discrete_time_condition(limits, dt, w_max)
    braking = 2.0 * (limits.a_max[0] - w_max)
    q = limits.q_min[0] + 1e-6
    v = -np.sqrt(braking * 1e-6)
    assert is_viable(q, v, limits, w_max)
    lb, ub = raw_bounds(np.array([q]), np.array([v]), limits, dt, w_max)
    assert lb[0] > ub[0] + 0.05
    u = np.linspace(-limits.a_max[0], limits.a_max[0], 2001)
    survives = step_is_safe(q, v, u + w_max, limits, dt, w_max, tol=0.0) & step_is_safe(
        q, v, u - w_max, limits, dt, w_max, tol=0.0
    )
    assert not survives.any()


def test_condition_checker_names_joint_value_limit_and_condition():
    limits = JointLimits([-2.0, -2.0], [2.0, 2.0], [5.0, 5.0], [10.0, 10.0])
    with pytest.raises(ValueError, match=r"joint 1: w_max = 4 .*a_max / 3.*3\.33333"):
        check_discrete_time_condition(limits, 0.1, [1.0, 4.0])
    with pytest.raises(ValueError, match=r"joint 0: .*v_max >= dt \(a_max \+ w_max\)"):
        check_discrete_time_condition(JointLimits(-2, 2, 1.05, 10), 0.1, 1.0)
    with pytest.raises(ValueError, match=r"joint 0: .*q_max - q_min >= dt\^2"):
        check_discrete_time_condition(JointLimits(-0.05, 0.05, 100, 10), 0.1, 0.5)
    with pytest.raises(ValueError, match="discrete-time condition"):
        acceleration_bounds(0.0, 0.0, limits, 0.1, 4.0)
    # Checked unless told not to: the unchecked call computes (no guarantee).
    acceleration_bounds(0.0, 0.0, limits, 0.1, 4.0, check_condition=False)


# ------------------------------------------------------------------------------------------------
# Non-viable states: Alg. 4
# ------------------------------------------------------------------------------------------------


def test_escape_returns_states_just_outside_the_kernel():
    limits = JointLimits(-2.0, 2.0, 5.0, 10.0)
    w_max = 10.0 / 3.0
    rng = np.random.default_rng(3)
    braking = 2.0 * (10.0 - w_max)
    q = rng.uniform(-2.0, 2.0, 200)
    excess = rng.uniform(1e-3, 0.5, 200)
    up = rng.random(200) < 0.5
    v = np.where(up, np.sqrt(braking * (2.0 - q)) + excess, -np.sqrt(braking * (q + 2.0)) - excess)
    assert not np.any(is_viable(q, v, limits, w_max))
    for kind in ("max", "min", "sign", "random"):
        result = escape_rollout(q, v, limits, 0.1, w_max, kind, max_steps=200, rng=rng)
        assert result.recovered.all(), (kind, result.message)
        assert "back in the robust kernel" in result.message
        assert np.all(result.steps >= 1)


def test_escape_says_when_it_cannot_recover():
    """Far beyond q_max, the velocity-sign adversary turns Alg. 4's full brake into a growing
    swing: each crossing of the range overshoots the other bound by (a_max + w)/(a_max - w) d
    minus the range, with fixed point d* = range (a_max - w) / (2 w) (= 4 rad here)."""
    limits = JointLimits(-2.0, 2.0, 5.0, 10.0)
    w_max = 10.0 / 3.0
    q = np.array([2.0 + 1.0, 2.0 + 8.0])  # at rest, 1 rad and 8 rad above q_max
    result = escape_rollout(q, np.zeros(2), limits, 0.1, w_max, "sign", max_steps=2000)
    assert result.recovered.tolist() == [True, False]
    assert result.steps[1] == -1
    assert "joints [1] did not return" in result.message


def test_escape_acceleration_is_the_full_brake_against_the_motion():
    limits = JointLimits(-2.0, 2.0, 5.0, 10.0)
    q = np.array([2.5, 2.5, -2.5, -2.5, 1.0, 1.0])
    v = np.array([1.0, -1.0, 1.0, -1.0, 9.0, -9.0])
    assert escape_acceleration(q, v, limits).tolist() == [-10, -10, 10, 10, -10, 10]
    for method in ("viability", "robust"):
        lb, ub = acceleration_bounds(q, v, limits, 0.1, 1.0, method)
        assert lb.tolist() == ub.tolist() == [-10, -10, 10, 10, -10, 10]


# ------------------------------------------------------------------------------------------------
# Symmetry, limits, published-code defects
# ------------------------------------------------------------------------------------------------


@cases(400)
@given(
    q=st.floats(-4.0, 4.0),
    v=st.floats(-12.0, 12.0),
    q_max=st.floats(0.1, 3.0),
    w_fraction=st.floats(0.0, 1.0),
    method=st.sampled_from(METHODS),
)
def test_mirror_symmetry(q, v, q_max, w_fraction, method):
    """bounds(-q, -v) == (-ub, -lb) exactly, for symmetric limits, inside and outside the kernel."""
    limits = JointLimits(-q_max, q_max, 6.0, 10.0)
    dt = 0.02
    w_max = w_fraction * 10.0 * discrete_time_condition(limits, dt).admissible_ratio[0]
    w_max *= 1 - 1e-6
    lb, ub = acceleration_bounds(q, v, limits, dt, w_max, method)
    lb_m, ub_m = acceleration_bounds(-q, -v, limits, dt, w_max, method)
    assert lb_m.tolist() == (-ub).tolist()
    assert ub_m.tolist() == (-lb).tolist()
    assert np.all((-10.0 <= lb) & (lb <= ub) & (ub <= 10.0))
    # Asymmetric limits: the mirrored joint sees [-q_max, -q_min].
    skewed = JointLimits(-0.5 * q_max, q_max, 6.0, 10.0)
    w_max = w_fraction * 10.0 * discrete_time_condition(skewed, dt).admissible_ratio[0] * 0.999
    lb, ub = acceleration_bounds(q, v, skewed, dt, w_max, method)
    lb_m, ub_m = acceleration_bounds(-q, -v, skewed.mirrored(), dt, w_max, method)
    assert lb_m.tolist() == (-ub).tolist()
    assert ub_m.tolist() == (-lb).tolist()


def test_published_defect_case_stays_in_actuator_range():
    """(q, v) = (1.9, 3) with limits [-2, 2], 5, 10, dt 0.1: published code returned -45."""
    limits = JointLimits(-2.0, 2.0, 5.0, 10.0)
    for method in METHODS:
        lb, ub = acceleration_bounds(1.9, 3.0, limits, 0.1, 10.0 / 3.0, method)
        assert -10.0 <= lb <= ub <= 10.0, method
        assert lb == ub == -10.0, method  # the full brake, not an overwritten value
        lb_m, ub_m = acceleration_bounds(-1.9, -3.0, limits, 0.1, 10.0 / 3.0, method)
        assert lb_m == ub_m == 10.0


def test_exact_at_the_position_limit():
    """q == q_max: at rest any non-positive acceleration is allowed by the position bound, the
    same in every method; moving up there is not viable."""
    limits = JointLimits(-2.0, 2.0, 5.0, 10.0)
    w_max = 2.0
    terms = upper_bound_terms(2.0, 0.0, limits, 0.1, w_max)
    assert terms.position[0] == pytest.approx(-w_max)
    assert terms.viability[0] == pytest.approx(-w_max)
    assert is_viable(2.0, 0.0, limits, w_max)
    assert not is_viable(2.0, 1e-3, limits, w_max)
    for method in ("viability", "robust"):
        lb, ub = acceleration_bounds(2.0, 0.0, limits, 0.1, w_max, method)
        expected_ub = 0.0 if method == "viability" else -w_max
        assert ub == pytest.approx(expected_ub)
        assert lb == pytest.approx(-10.0)


def test_naive_bounds_match_equation_1_2():
    limits = JointLimits(-2.0, 2.0, 5.0, 10.0)
    q, v, dt = np.array([0.0, 1.5, -1.0]), np.array([0.0, 2.0, -4.0]), 0.1
    lb, ub = acceleration_bounds(q, v, limits, dt, method="naive")
    ub_expected = np.minimum(np.minimum(10.0, (5.0 - v) / dt), 2 * (2.0 - q - dt * v) / dt**2)
    lb_expected = np.maximum(np.maximum(-10.0, (-5.0 - v) / dt), 2 * (-2.0 - q - dt * v) / dt**2)
    assert np.allclose(ub, np.clip(ub_expected, -10, 10))
    assert np.allclose(lb, np.clip(lb_expected, -10, 10))


def test_naive_and_viability_ignore_the_disturbance():
    limits = JointLimits(-2.0, 2.0, 5.0, 10.0)
    for method in ("naive", "viability"):
        a = acceleration_bounds(1.0, 1.0, limits, 0.1, 0.0, method)
        b = acceleration_bounds(1.0, 1.0, limits, 0.1, 3.0, method)
        assert np.array_equal(a, b)
    robust = acceleration_bounds(1.5, 2.5, limits, 0.1, 3.0)
    viability = acceleration_bounds(1.5, 2.5, limits, 0.1, 0.0, "viability")
    assert robust[1] < viability[1]


def test_batch_shapes():
    limits = JointLimits([-1.0, -2.0], [1.0, 2.0], [3.0, 4.0], [10.0, 20.0])
    q = np.zeros((5, 2))
    lb, ub = acceleration_bounds(q, 0.5, limits, 0.05, [1.0, 2.0])
    assert lb.shape == ub.shape == (5, 2)
    single = JointLimits(-2.0, 2.0, 5.0, 10.0)
    lb, ub = acceleration_bounds(np.linspace(-1, 1, 7), 0.0, single, 0.1)
    assert lb.shape == (7,)


# ------------------------------------------------------------------------------------------------
# Validation
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(q_min=[0, 1], q_max=[1, 0.5], v_max=1, a_max=1), r"joint 1: q_min = 1.0 .* < q_max"),
        (dict(q_min=0, q_max=1, v_max=[1, -2], a_max=1), r"joint 1: v_max = -2.0 must be > 0"),
        (dict(q_min=0, q_max=1, v_max=1, a_max=0), r"joint 0: a_max = 0.0 must be > 0"),
        (dict(q_min=[0, np.nan], q_max=1, v_max=1, a_max=1), r"joint 1: q_min = nan .*finite"),
        (dict(q_min=[0, 0, 0], q_max=[1, 1], v_max=1, a_max=1), r"incompatible lengths"),
    ],
)
def test_joint_limits_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        JointLimits(**kwargs)


def test_joint_limits_broadcast_and_are_read_only():
    limits = JointLimits(-1.0, [1.0, 2.0, 3.0], 2.0, 5.0)
    assert limits.n_joints == 3
    assert limits.q_min.tolist() == [-1.0, -1.0, -1.0]
    with pytest.raises(ValueError):
        limits.q_max[0] = 7.0


def test_bad_arguments_are_named():
    limits = JointLimits(-2.0, 2.0, 5.0, 10.0)
    with pytest.raises(ValueError, match="method = 'fast'"):
        acceleration_bounds(0.0, 0.0, limits, 0.1, method="fast")
    with pytest.raises(ValueError, match=r"dt = -0\.1"):
        acceleration_bounds(0.0, 0.0, limits, -0.1)
    with pytest.raises(ValueError, match=r"w_max = -1.0 must be finite and in \[0, a_max\)"):
        acceleration_bounds(0.0, 0.0, limits, 0.1, -1.0)
    with pytest.raises(ValueError, match="state must be finite"):
        acceleration_bounds(np.nan, 0.0, limits, 0.1)
    with pytest.raises(ValueError, match="disturbance kind"):
        disturbance("gaussian", 1.0, 0.0)


def test_random_disturbance_covers_the_whole_interval():
    """Drawn from [-w_max, w_max] (a published script drew from (-w_max/2, w_max/2))."""
    w = disturbance("random", 2.0, np.zeros(20000), np.random.default_rng(0))
    assert w.min() < -1.95 and w.max() > 1.95
    assert np.all(np.abs(w) <= 2.0)
    assert disturbance("sign", 2.0, np.array([-1.0, 0.0, 3.0])).tolist() == [-2.0, 2.0, 2.0]


def test_within_step_extremes_are_exact():
    q, v, a, dt = 0.0, 2.0, -40.0, 0.1  # turns at t = 0.05 s, peak q = 0.05
    assert max_position_within_step(q, v, a, dt) == pytest.approx(0.05)
    t = np.linspace(0, dt, 10001)
    path = q + t * v + 0.5 * t**2 * a
    assert max_position_within_step(q, v, a, dt) == pytest.approx(path.max(), abs=1e-9)
    assert min_position_within_step(q, v, a, dt) == pytest.approx(path.min(), abs=1e-12)
