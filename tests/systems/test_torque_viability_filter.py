"""The compiled tick of the torque-aware filter (systems/torque_viability_filter_kernel.py)
against its reference, ``synthesis.kernels.torque_aware_bounds`` and the clamp: the same bits
on random states, the same trajectories in whole simulations, the same errors."""

from __future__ import annotations

import dataclasses
from functools import partial

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from robust_dexterity.models.pendulums import add_double_pendulum, add_simple_pendulum
from robust_dexterity.sims.kernels import simulate
from robust_dexterity.sims.kernels.study import (
    DOUBLE_PENDULUM_DT,
    DOUBLE_PENDULUM_TORQUE_DISTURBANCE,
    PENDULUM_AUTHORITIES,
    certify_double_pendulum,
    double_pendulum_dynamics,
    sample_certified_states,
)
from robust_dexterity.synthesis import kernels as K
from robust_dexterity.systems import torque_viability_filter as filter_module
from robust_dexterity.systems import torque_viability_filter_kernel as kernel
from robust_dexterity.systems.torque_viability_filter import TorqueViabilityFilter

PENDULUM = K.PendulumParameters(length=2.0)
add_pendulum = partial(
    add_simple_pendulum,
    mass=PENDULUM.mass,
    length=PENDULUM.length,
    torque_limit=PENDULUM.torque_limit,
)


def _pendulum_set(authority: str) -> K.CertifiedInvariantSet:
    return K.certify_invariant_set(
        K.pendulum_dynamics(PENDULUM),
        PENDULUM.q_min,
        PENDULUM.q_max,
        PENDULUM.v_max,
        DOUBLE_PENDULUM_DT,
        DOUBLE_PENDULUM_TORQUE_DISTURBANCE,
        **PENDULUM_AUTHORITIES[authority],
    )


# (add_model, certified set): every set the demo simulates through the compiled tick
CASES = {
    "pendulum asymmetric": (add_pendulum, lambda: _pendulum_set("asymmetric")),
    "pendulum position dependent": (add_pendulum, lambda: _pendulum_set("position_dependent")),
    "double pendulum position dependent": (
        add_double_pendulum,
        lambda: certify_double_pendulum(double_pendulum_dynamics(), "position_dependent"),
    ),
}


@pytest.fixture(scope="module", params=list(CASES))
def case(request):
    add_model, make_set = CASES[request.param]
    certified = make_set()
    assert certified.asymmetric and kernel.reference_cannot_fail(certified)
    return add_model, certified


def _states(certified, count: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """Anywhere around the box (outside the set too: Alg. 4), the same with the last joint
    at rest (Alg. 4's 0), on the set's boundary (crossed sides, ulp-close to the kernel) and
    exactly on it, and at the box's corners with signed zeros."""
    lim = certified.limits
    n = lim.n_joints
    span = lim.q_max - lim.q_min
    q_any = rng.uniform(lim.q_min - 0.2 * span, lim.q_max + 0.2 * span, (count, n))
    v_any = rng.uniform(-1.3 * lim.v_max, 1.3 * lim.v_max, (count, n))
    v_rest = v_any.copy()
    v_rest[:, -1] = 0.0
    q_edge, v_edge = sample_certified_states(certified, count, rng)
    low, high = certified.velocity_range(q_edge)
    corners = np.array([lim.q_min, lim.q_max, -lim.q_min, -lim.q_max, np.zeros(n), -np.zeros(n)])
    q = np.concatenate([q_any, q_any, q_edge, q_edge, q_edge, corners])
    v = np.concatenate([v_any, v_rest, v_edge, high, low, np.zeros((3, n)), -np.zeros((3, n))])
    return q, v


def _assert_same_bits(a, b):
    """Equal including the sign of zeros (which a clamp or Alg. 4's 0 can pass on)."""
    assert a.shape == b.shape and a.dtype == b.dtype
    np.testing.assert_array_equal(a.view(np.uint64), b.view(np.uint64), err_msg=f"{a} != {b}")


def test_compiled_bounds_and_command_are_the_reference_bits(case):
    """About 5000 states per set: ``[lb, ub]`` and the clamped command equal, bit for bit, what
    ``torque_aware_bounds`` and the filter's clamp give."""
    _, certified = case
    rng = np.random.default_rng(5)
    q, v = _states(certified, 1000, rng)
    n = certified.limits.n_joints
    packed = kernel.pack_constants(certified)
    command, bounds = np.empty(n), np.empty(2 * n)
    outside = 0
    for k in range(len(q)):
        desired = rng.uniform(-50.0, 50.0, n) if k % 5 else np.zeros(n)
        kernel.clamp_command(np.concatenate([q[k], v[k]]), desired, *packed, command, bounds)
        lb, ub = K.torque_aware_bounds(certified, q[k], v[k])
        _assert_same_bits(bounds, np.concatenate([lb, ub]))
        _assert_same_bits(command, np.minimum(np.maximum(desired, lb), ub))
        outside += not certified.contains(q[k], v[k], tol=1e-9)
    assert outside > 400  # Alg. 4's brake was compared too


def _simulate(add_model, certified, reference_bounds: bool, monkeypatch):
    with monkeypatch.context() as patch:
        patch.setattr(
            simulate,
            "TorqueViabilityFilter",
            partial(TorqueViabilityFilter, reference_bounds=reference_bounds),
        )
        rng = np.random.default_rng(9)
        q0, v0 = sample_certified_states(certified, 1, rng)
        return simulate.simulate_torque_limited(
            add_model, certified, q0[0], v0[0], 1.0, seed=1, disturbance_kind="random"
        )


def test_whole_simulation_follows_the_reference_path(case, monkeypatch):
    """A Drake simulation with the compiled tick retraces the one with the reference bounds."""
    add_model, certified = case
    compiled = _simulate(add_model, certified, False, monkeypatch)
    reference = _simulate(add_model, certified, True, monkeypatch)
    np.testing.assert_array_equal(compiled.times, reference.times)
    for name in ("q", "v", "commanded_torque", "applied_torque"):
        np.testing.assert_allclose(
            getattr(compiled, name), getattr(reference, name), rtol=0.0, atol=1e-9, err_msg=name
        )
    assert compiled.max_limit_violation == reference.max_limit_violation
    assert compiled.left_certified_set == reference.left_certified_set


def _one_update(system, x, desired):
    context = system.CreateDefaultContext()
    system.GetInputPort("state").FixValue(context, x)
    system.GetInputPort("desired_acceleration").FixValue(context, desired)
    state = context.get_mutable_discrete_state()
    system.CalcForcedDiscreteVariableUpdate(context, state)
    context.SetDiscreteState(state)
    return [system.GetOutputPort(p).Eval(context) for p in ("torque", "acceleration", "bounds")]


def _plant(add_model):
    plant = MultibodyPlant(0.0)
    add_model(plant)
    plant.Finalize()
    return plant


def test_filter_takes_the_compiled_tick_with_the_reference_outputs(case, monkeypatch):
    add_model, certified = case
    plant = _plant(add_model)
    n = certified.limits.n_joints
    rng = np.random.default_rng(1)
    q, v = sample_certified_states(certified, 20, rng)
    reference = TorqueViabilityFilter(plant, certified, reference_bounds=True)
    expected = [
        _one_update(reference, np.concatenate([q[k], v[k]]), np.full(n, 40.0)) for k in range(20)
    ]
    compiled = TorqueViabilityFilter(plant, certified)

    def no_reference(*args):
        raise AssertionError("the compiled tick should not need the reference")

    monkeypatch.setattr(filter_module, "torque_aware_bounds", no_reference)
    for k in range(20):
        got = _one_update(compiled, np.concatenate([q[k], v[k]]), np.full(n, 40.0))
        for a, b in zip(got, expected[k], strict=True):
            _assert_same_bits(a, b)


def test_non_finite_input_raises_the_filter_error(case):
    add_model, certified = case
    n = certified.limits.n_joints
    system = TorqueViabilityFilter(_plant(add_model), certified)
    x = np.zeros(2 * n)
    x[n] = np.nan
    with pytest.raises(ValueError, match="TorqueViabilityFilter: non-finite input at t = 0 s"):
        _one_update(system, x, np.zeros(n))
    with pytest.raises(ValueError, match="non-finite input"):
        _one_update(system, np.zeros(2 * n), np.full(n, np.inf))


def test_an_authority_below_w_max_raises_the_reference_error_at_the_tick():
    """The compiled tick is only taken when the reference's per-tick checks cannot fail; else
    the filter still builds and its first update raises what the reference raises."""
    certified = _pendulum_set("position_dependent")
    weak = dataclasses.replace(
        certified,
        down_cells=[np.full_like(certified.down_cells[0], 0.5 * certified.w_max[0])],
    )
    assert not kernel.reference_cannot_fail(weak)
    system = TorqueViabilityFilter(_plant(add_pendulum), weak)
    with pytest.raises(ValueError, match=r"w_max = .* must be finite and in \[0, a_max\)"):
        _one_update(system, np.array([0.2, 0.0]), np.zeros(1))
