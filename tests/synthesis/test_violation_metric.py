"""The one joint-limit violation metric (synthesis/viability.py): exact within a step for the
ideal plant, equal to dense sampling of the same trajectories; the sampled variant groups by step."""

import numpy as np
from robust_dexterity.synthesis.viability import (
    VIOLATION_TOLERANCE,
    JointLimits,
    limit_excess,
    sampled_step_violations,
    step_double_integrator,
    step_violations,
    violation_summary,
)

LIMITS = JointLimits([-1.0, -0.5], [1.0, 0.5], [2.0, 1.0], [10.0, 10.0])


def _rollout(rng, steps, dt):
    q = np.zeros((2, steps + 1))
    v = np.zeros((2, steps + 1))
    q[:, 0] = rng.uniform(-1.2, 1.2, 2)
    v[:, 0] = rng.uniform(-2.5, 2.5, 2)
    c = rng.uniform(-12.0, 12.0, (2, steps))
    for k in range(steps):
        q[:, k + 1], v[:, k + 1] = step_double_integrator(q[:, k], v[:, k], c[:, k], dt)
    return q, v, c


def test_exact_step_metric_bounds_and_matches_dense_sampling():
    rng = np.random.default_rng(0)
    dt = 0.1
    tau = np.linspace(0.0, dt, 2001)
    for _ in range(200):
        q, v, c = _rollout(rng, 5, dt)
        position, velocity = step_violations(q, v, c, LIMITS, dt)
        # Dense samples of each step's parabola never exceed the exact value, and come close.
        qs = q[:, :-1, None] + v[:, :-1, None] * tau + 0.5 * c[:, :, None] * tau**2
        vs = v[:, :-1, None] + c[:, :, None] * tau
        dense_p, dense_v = limit_excess(qs.reshape(2, -1), vs.reshape(2, -1), LIMITS)
        dense_p = dense_p.reshape(2, 5, -1).max(axis=2)
        dense_v = dense_v.reshape(2, 5, -1).max(axis=2)
        assert np.all(dense_p <= position + 1e-12) and np.all(dense_v <= velocity + 1e-12)
        np.testing.assert_allclose(position, dense_p, atol=1e-5)
        np.testing.assert_allclose(velocity, dense_v, atol=1e-12)


def test_summary_counts_steps_with_any_joint_violating():
    position = np.array([[0.0, 2e-9, 0.0, 0.0], [0.0, 0.0, 0.3, 0.0]])
    velocity = np.array([[0.0, 0.0, 0.0, VIOLATION_TOLERANCE / 2], [0.0, 0.0, 0.1, 0.0]])
    summary = violation_summary(position, velocity)
    assert summary == {
        "max_position_violation": 0.3,
        "max_velocity_violation": 0.1,
        "steps_in_violation": 2,  # the round-off of the last step is not a violation
        "steps": 4,
    }


def test_sampled_metric_groups_samples_by_control_step():
    t = np.array([0.0, 0.05, 0.1, 0.15, 0.2, 0.29])
    q = np.array([[0.0, 1.5, 0.0, 0.0, 0.0, -1.25], [0.0, 0.0, 0.0, 0.7, 0.0, 0.0]])
    v = np.zeros_like(q)
    position, velocity = sampled_step_violations(t, q, v, LIMITS, 0.1, 3)
    np.testing.assert_allclose(position, [[0.5, 0.0, 0.25], [0.0, 0.2, 0.0]])
    assert not velocity.any()
