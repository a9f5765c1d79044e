"""Interval recursive Newton-Euler: equal to Drake's inverse dynamics at points, and an
enclosure over boxes (every sampled state inside a box has its torque inside the result)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import MultibodyForces
from robust_dexterity.models import pendulums, robots
from robust_dexterity.synthesis.interval_rnea import IntervalInverseDynamics, cell_scales
from robust_dexterity.synthesis.intervals import Interval


def _plant(name):
    plant = MultibodyPlant(0.0)
    if name == "double_pendulum":
        pendulums.add_double_pendulum(plant)
        plant.Finalize()
    else:
        robots.add_robot(plant, name)
    return plant


def _drake_tau(plant, ctx, forces, q, v, a):
    plant.SetPositions(ctx, q)
    plant.SetVelocities(ctx, v)
    plant.CalcForceElementsContribution(ctx, forces)
    return plant.CalcInverseDynamics(ctx, a, forces)


@pytest.mark.parametrize(
    "name",
    ["double_pendulum", "panda", "ur5", "kinova", pytest.param("baxter", marks=pytest.mark.slow)],
)
def test_points_equal_drake_and_boxes_enclose(name):
    plant = _plant(name)
    rnea = IntervalInverseDynamics(plant)
    ctx, forces = plant.CreateDefaultContext(), MultibodyForces(plant)
    n = plant.num_velocities()
    rng = np.random.default_rng(5)
    for _ in range(10):
        q, v, a = rng.normal(size=(3, n))
        tau = _drake_tau(plant, ctx, forces, q, v, a)
        box = rnea.torque(Interval(q[:, None]), Interval(v[:, None]), Interval(a[:, None]))
        assert np.all(box.lo[:, 0] <= tau) and np.all(tau <= box.hi[:, 0])
        np.testing.assert_allclose(box.mid[:, 0], tau, atol=1e-12 * (1 + np.abs(tau).max()))
    # 20 boxes of width 0.2, 30 points in each.
    c = rng.normal(size=(3, n, 20))
    r = 0.1
    box = rnea.torque(
        Interval(c[0] - r, c[0] + r), Interval(c[1] - r, c[1] + r), Interval(c[2] - r, c[2] + r)
    )
    for k in range(20):
        for _ in range(30):
            q, v, a = (c[i][:, k] + rng.uniform(-r, r, n) for i in range(3))
            tau = _drake_tau(plant, ctx, forces, q, v, a)
            assert np.all(box.lo[:, k] <= tau) and np.all(tau <= box.hi[:, k])


def test_cell_scale_is_sound_at_sampled_states():
    plant = _plant("double_pendulum")
    rnea = IntervalInverseDynamics(plant)
    lo, hi = np.array([[-0.6], [-0.6]]), np.array([[0.0], [0.6]])
    d = np.array([1.0, 1.0])
    effort = np.array([25.0, 10.0])
    s = float(cell_scales(rnea, lo, hi, [2.0, 2.0], d, -effort, effort)[0])
    assert s > 0.0
    ctx, forces = plant.CreateDefaultContext(), MultibodyForces(plant)
    rng = np.random.default_rng(0)
    for _ in range(500):
        q = rng.uniform(lo[:, 0], hi[:, 0])
        v = rng.uniform(-2.0, 2.0, 2)
        for signs in ([1, 1], [1, -1], [-1, 1], [-1, -1]):
            tau = _drake_tau(plant, ctx, forces, q, v, s * d * np.array(signs))
            assert np.all(np.abs(tau) <= effort)
