"""The structured certificate's building blocks: the exact reductions it relies on (a joint
about the gravity axis changes nothing; a full turn is one period; branches are independent),
soundness of one cell's scale on an arm against Drake's exact torques, and bad input."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from robust_dexterity.models import pendulums, robots
from robust_dexterity.synthesis.torque_bounds import _PlantDynamics, exact_scale, sample_states
from robust_dexterity.synthesis.torque_certificate import StructuredTorqueBounds
from robust_dexterity.systems.robot_filter import robot_joints


def _arm(name):
    plant = MultibodyPlant(0.0)
    h = robots.add_robot(plant, name)
    rj = robot_joints(plant, h.model_instance, 1.0, position_limits=h.position_limits)
    return plant, rj


@pytest.mark.parametrize("name", ["panda", "ur5", "kinova"])
def test_frozen_joint_changes_no_torque_and_full_turns_are_periodic(name):
    plant, rj = _arm(name)
    L = rj.limits
    bounds = StructuredTorqueBounds(
        plant, rj.velocity_indices, rj.position_indices, L.q_min, L.q_max, L.v_max
    )
    assert bounds.frozen.tolist() == [True] + [False] * (len(rj.names) - 1)
    dyn = _PlantDynamics(plant, rj.velocity_indices, rj.position_indices)
    rng = np.random.default_rng(2)
    for _ in range(20):
        q = rng.uniform(L.q_min, L.q_max)
        v = rng.uniform(-L.v_max, L.v_max)
        M, h = dyn.at(q, v)
        turned = q.copy()
        turned[0] += rng.uniform(-3.0, 3.0)  # about the gravity axis
        M2, h2 = dyn.at(turned, v)
        np.testing.assert_allclose(M2, M, atol=1e-12)
        np.testing.assert_allclose(h2, h, atol=1e-10)
        for k in np.flatnonzero(bounds.periodic):
            shifted = q.copy()
            shifted[k] += 2.0 * np.pi
            np.testing.assert_allclose(dyn.at(shifted, v)[1], h, atol=1e-10)
    # The gravity torque of the frozen joint is zero up to rounding, within the bound used.
    for _ in range(50):
        g0 = dyn.at(rng.uniform(L.q_min, L.q_max), 0 * L.v_max)[1][0]
        assert abs(g0) <= bounds.frozen_gravity[0] < 1e-9


def test_no_joint_of_the_double_pendulum_is_frozen():
    plant = MultibodyPlant(0.0)
    instance = pendulums.add_double_pendulum(plant)
    plant.Finalize()
    rj = robot_joints(plant, instance, 1.0)
    L = rj.limits
    bounds = StructuredTorqueBounds(plant, [0, 1], [0, 1], L.q_min, L.q_max, L.v_max)
    assert not bounds.frozen.any() and bounds.branches[0].tolist() == [0, 1]


@pytest.mark.parametrize("name", ["ur5", "kinova", "panda"])
def test_cell_scale_is_below_the_exact_scale_at_every_sampled_state(name):
    # Cells of three sizes around random centres; 150 states in each, corners included.
    plant, rj = _arm(name)
    L = rj.limits
    v_max = 0.5 * L.v_max
    bounds = StructuredTorqueBounds(
        plant, rj.velocity_indices, rj.position_indices, L.q_min, L.q_max, v_max
    )
    dyn = _PlantDynamics(plant, rj.velocity_indices, rj.position_indices)
    rng = np.random.default_rng(4)
    d = rng.uniform(0.1, 1.0, len(rj.names))
    effort = rj.effort
    for width, affine in ((0.1, True), (0.8, True), (3.0, False)):
        centre = rng.uniform(bounds.q_min, bounds.q_max, size=(4, len(d))).T
        lo, hi = centre - width / 2, centre + width / 2
        lo[0] = hi[0] = centre[0]
        s, _, _ = bounds.cell_scales(lo, hi, d, -effort, effort, affine=affine)
        for k in range(lo.shape[1]):
            q, v = sample_states(lo[:, k], hi[:, k], v_max, 150, rng)
            exact = [
                exact_scale(*dyn.at(qq, vv), d, -effort, effort)
                for qq, vv in zip(q, v, strict=True)
            ]
            assert s[k] <= min(exact)


def test_branches_of_baxter_are_certified_separately():
    plant = MultibodyPlant(0.0)
    h = robots.add_robot(plant, "baxter")
    rj = robot_joints(plant, h.model_instance, 1.0, position_limits=h.position_limits)
    L = rj.limits
    bounds = StructuredTorqueBounds(
        plant, rj.velocity_indices, rj.position_indices, L.q_min, L.q_max, L.v_max
    )
    assert [b.tolist() for b in bounds.branches] == [list(range(7)), list(range(7, 14))]


def test_joints_whose_position_and_velocity_indices_differ_are_refused():
    plant, rj = _arm("ur5")
    L = rj.limits
    with pytest.raises(ValueError, match="position index equal to its velocity index"):
        StructuredTorqueBounds(plant, [0, 1], [1, 0], L.q_min[:2], L.q_max[:2], L.v_max[:2])
