"""The torque-limited double pendulum: the certified invariant set, the torque-aware filter in a
Drake simulation with saturated torques, and the coarse brute-force comparison."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from robust_dexterity.models.pendulums import add_double_pendulum, add_simple_pendulum
from robust_dexterity.sims.kernels.simulate import simulate_torque_limited
from robust_dexterity.sims.kernels.study import (
    certify_double_pendulum,
    double_pendulum_box,
    sample_certified_states,
)
from robust_dexterity.synthesis import kernels as K
from robust_dexterity.synthesis.intervals import PlantIntervalDynamics
from robust_dexterity.systems.torque_viability_filter import TorqueViabilityFilter


@pytest.fixture(scope="module")
def plant():
    plant = MultibodyPlant(0.0)
    add_double_pendulum(plant)
    plant.Finalize()
    return plant


@pytest.fixture(scope="module")
def dynamics(plant):
    return PlantIntervalDynamics(plant)


@pytest.fixture(scope="module")
def certified(dynamics):
    return certify_double_pendulum(dynamics, "symmetric")


def test_certificate_numbers(certified):
    assert certified.condition_satisfied
    assert np.all(certified.limits.a_max > 1.0)
    assert np.all(certified.w_max < 0.3 * certified.limits.a_max)


def test_commanded_accelerations_need_torques_within_limits(plant, dynamics, certified):
    """Every |u| <= a_max at 5000 random states of the box needs |M u + h| <= tau_max
    (the float plant's M and h, not the compiled expressions)."""
    rng = np.random.default_rng(11)
    lim = certified.limits
    context = plant.CreateDefaultContext()
    tau_max = dynamics.effort_upper
    worst = 0.0
    for _ in range(5000):
        q = rng.uniform(lim.q_min, lim.q_max)
        v = rng.uniform(-lim.v_max, lim.v_max)
        u = rng.choice([-1.0, 1.0], 2) * lim.a_max * rng.uniform(0.9, 1.0, 2)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        tau = (
            plant.CalcMassMatrix(context) @ u
            + plant.CalcBiasTerm(context)
            - plant.CalcGravityGeneralizedForces(context)
        )
        worst = max(worst, float(np.max(np.abs(tau) / tau_max)))
    assert worst <= 1.0
    assert worst > 0.4  # and a_max is not vacuous


def test_effective_disturbance_bound_holds_over_a_held_step(dynamics, certified):
    """Hold tau = M(q_k) u + h(q_k, v_k) + d for one period from 3000 random states (RK4 with
    40 substeps): the realized acceleration stays within u +- w_max throughout."""
    rng = np.random.default_rng(2)
    lim, dt = certified.limits, certified.dt
    count = 3000
    q = rng.uniform(lim.q_min, lim.q_max, (count, 2)).T
    v = rng.uniform(-lim.v_max, lim.v_max, (count, 2)).T
    u = (rng.choice([-1.0, 1.0], (count, 2)) * lim.a_max).T
    d = (rng.choice([-1.0, 1.0], (count, 2)) * certified.torque_disturbance).T
    tau = np.einsum("ijb,jb->ib", dynamics.mass_matrix(q), u) + dynamics.bias(q, v) + d

    def accel(qs, vs):
        mass = np.moveaxis(dynamics.mass_matrix(qs), -1, 0)
        return np.linalg.solve(mass, (tau - dynamics.bias(qs, vs)).T[..., None])[..., 0].T

    h = dt / 40
    worst = np.zeros(2)
    for _ in range(40):
        k1q, k1v = v, accel(q, v)
        k2q, k2v = v + 0.5 * h * k1v, accel(q + 0.5 * h * k1q, v + 0.5 * h * k1v)
        k3q, k3v = v + 0.5 * h * k2v, accel(q + 0.5 * h * k2q, v + 0.5 * h * k2v)
        k4q, k4v = v + h * k3v, accel(q + h * k3q, v + h * k3v)
        q = q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
        v = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        worst = np.maximum(worst, np.max(np.abs(accel(q, v) - u), axis=1))
    assert np.all(worst <= certified.w_max)


def test_no_certified_state_leaves_the_limits_under_saturated_torques(certified):
    """Drake simulation (continuous plant, saturation, bounded torque disturbance) from states
    on the boundary of the certified set, with a reckless desired acceleration."""
    rng = np.random.default_rng(7)
    q0s, v0s = sample_certified_states(certified, 4, rng)
    for k, kind in enumerate(("random", "sign", "max", "min")):
        run = simulate_torque_limited(
            add_double_pendulum, certified, q0s[k], v0s[k], 1.5, seed=k, disturbance_kind=kind
        )
        assert run.max_limit_violation == 0.0
        assert not run.left_certified_set
        assert not run.saturation_acted  # the torques were within their limits all along
        # the reckless command really pushed: some joint came close to a position limit
        gap = np.minimum(
            certified.limits.q_max - run.q.max(axis=0), run.q.min(axis=0) - certified.limits.q_min
        )
        assert np.min(gap) < 0.1


def test_filter_clamps_and_maps_to_torque(plant, certified):
    """One update of the system: the torque is M u + h of the clamped command."""
    system = TorqueViabilityFilter(plant, certified)
    context = system.CreateDefaultContext()
    from robust_dexterity.synthesis.viability import max_viable_velocity

    # joint 1 just inside the set's upper boundary, 0.1 rad from its limit
    v_edge = float(max_viable_velocity(0.5, certified.limits.select(0), certified.w_max[0])[0])
    x = np.array([0.5, -0.2, v_edge - 1e-4, 0.3])
    system.GetInputPort("state").FixValue(context, x)
    system.GetInputPort("desired_acceleration").FixValue(context, np.array([50.0, -50.0]))
    state = context.get_mutable_discrete_state()
    system.CalcForcedDiscreteVariableUpdate(context, state)
    context.SetDiscreteState(state)
    command = system.GetOutputPort("acceleration").Eval(context)
    bounds = system.GetOutputPort("bounds").Eval(context)
    assert np.all(command >= bounds[:2] - 1e-12) and np.all(command <= bounds[2:] + 1e-12)
    assert command[0] < 0.0  # it must brake, whatever the desired +50 says
    assert command[1] == pytest.approx(max(-50.0, bounds[1]))
    plant_context = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(plant_context, x)
    expected = (
        plant.CalcMassMatrix(plant_context) @ command
        + plant.CalcBiasTerm(plant_context)
        - plant.CalcGravityGeneralizedForces(plant_context)
    )
    np.testing.assert_allclose(system.GetOutputPort("torque").Eval(context), expected, atol=1e-10)


def test_filter_rejects_a_plant_of_another_size(certified):
    one = MultibodyPlant(0.0)
    add_simple_pendulum(one)
    one.Finalize()
    with pytest.raises(ValueError, match="certified set has 2 joints"):
        TorqueViabilityFilter(one, certified)


def test_too_large_disturbance_is_rejected(dynamics):
    with pytest.raises(ValueError, match="effective disturbance bound"):
        K.certify_invariant_set(dynamics, -0.6, 0.6, 2.0, 1e-3, torque_disturbance=5.0)


def test_conservatism_against_coarse_brute_force(dynamics, certified):
    """A 5^4 grid: braking with saturated torques (three strategies) finds viable states; the
    certified set is a real but conservative part of what is viable."""
    box = double_pendulum_box()
    q, v, brute = K.brute_force_viable(
        dynamics, box["q_min"], box["q_max"], box["v_max"], points_per_dim=5
    )
    inside = certified.contains(q, v)
    union = inside | brute
    share = inside.sum() / union.sum()
    assert 0.6 < share < 0.98  # measured 0.80 on this grid
    assert np.sum(brute & ~inside) > 0  # viable states the certificate misses
    # states leaving a position bound at full speed are never viable
    leaving = (q[:, 0] == box["q_max"]) & (v[:, 0] > 0.0)
    assert not np.any(brute[leaving]) and not np.any(inside[leaving])


@pytest.fixture(scope="module")
def position_dependent(dynamics):
    return certify_double_pendulum(dynamics, "position_dependent")


def test_position_dependent_authority_is_monotone_and_larger(certified, position_dependent):
    c = position_dependent
    assert c.asymmetric and c.condition_satisfied
    for down, up in zip(c.down_cells, c.up_cells, strict=True):
        assert np.all(np.diff(down) >= 0.0)  # never decreases towards q_max
        assert np.all(np.diff(up) <= 0.0)  # never decreases towards q_min
    assert np.all(c.accel_down > certified.limits.a_max)


def test_position_dependent_bounds_never_conflict_on_the_set(position_dependent):
    """On a 9^4 grid, at every state of the set the filter's bounds are consistent and within
    the authority of the state's cell."""
    box = double_pendulum_box()
    axes = [np.linspace(box["q_min"], box["q_max"], 9)] * 2 + [
        np.linspace(-box["v_max"], box["v_max"], 9)
    ] * 2
    grid = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    q, v = grid[:, :2], grid[:, 2:]
    inside = position_dependent.contains(q, v)
    assert inside.sum() > 3000
    lb, ub = K.torque_aware_bounds(position_dependent, q[inside], v[inside])
    down, up = position_dependent.authority(q[inside])
    assert np.all(lb <= ub)
    assert np.all(lb >= -down) and np.all(ub <= up)


def test_position_dependent_set_is_kept_under_saturated_torques(position_dependent):
    rng = np.random.default_rng(17)
    q0s, v0s = sample_certified_states(position_dependent, 3, rng)
    for k, kind in enumerate(("sign", "max", "random")):
        run = simulate_torque_limited(
            add_double_pendulum,
            position_dependent,
            q0s[k],
            v0s[k],
            1.5,
            seed=k,
            disturbance_kind=kind,
        )
        assert run.max_limit_violation == 0.0
        assert not run.left_certified_set
        assert not run.saturation_acted


def test_cli_double_pendulum_json(tmp_path, capsys):
    from robust_dexterity.sims.cli import main

    assert main(["kernel", "double-pendulum", "--sims", "1", "--out", str(tmp_path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["simulations"]["max_limit_violation"] == 0.0
    assert report["simulations"]["saturation_acted"] is False
    assert 0.0 < report["worst_gap_percent"] < 15.0  # position dependent: 94.9 % measured
    shares = {k: v["share_of_viable_percent"] for k, v in report["certified"].items()}
    assert shares["position_dependent"] > shares["symmetric"] + 10.0
    for key in ("v_max_viable_at_q0_exact", "v_max_viable_at_q0_approx", "box_count", "seconds"):
        assert key in report
    assert tmp_path / "kernels" / "kernel_double_pendulum.png"  # as rdex demo.is_file()
    # The terminal summary reads the same report (it once named keys the report no longer had).
    from robust_dexterity.sims.kernels.cli import double_pendulum_summary

    assert "viable grid states" in double_pendulum_summary(report)
