"""Interval recursive Newton-Euler: equal to Drake's inverse dynamics at points, and an
enclosure over boxes (every sampled state inside a box has its torque inside the result)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    MultibodyForces,
    PrismaticJoint,
    RevoluteJoint,
    SpatialInertia,
)
from robust_dexterity.models import pendulums, robots
from robust_dexterity.synthesis.interval_rnea import AffineForm, IntervalInverseDynamics
from robust_dexterity.synthesis.intervals import Interval
from robust_dexterity.synthesis.torque_certificate import StructuredTorqueBounds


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


@pytest.mark.parametrize(
    "name",
    ["double_pendulum", "panda", "ur5", "kinova", pytest.param("baxter", marks=pytest.mark.slow)],
)
def test_ball_and_affine_forms_enclose_sampled_states(name):
    # Cells from narrow (affine territory) to a full turn of every joint (ball territory);
    # the velocity either a point or the whole box |v| <= 2. Damping is left out of both.
    plant = _plant(name)
    rnea = IntervalInverseDynamics(plant)
    ctx, forces = plant.CreateDefaultContext(), MultibodyForces(plant)
    n = plant.num_velocities()
    rng = np.random.default_rng(3)
    for radius in (0.02, 0.3, 1.2, np.pi):
        C = 6
        centre = rng.uniform(-np.pi, np.pi, size=(n, C))
        rad = np.full((n, C), radius)
        v_mid = rng.normal(size=(n, C))
        a_mid = rng.normal(size=(n, C))
        V_box = Interval(-np.full((n, C), 2.0), np.full((n, C), 2.0))
        ball_point = rnea.torque_ball(centre, rad, Interval(v_mid), Interval(a_mid))
        ball_box = rnea.torque_ball(centre, rad, V_box, Interval(a_mid))
        forms = rnea.torque_affine(
            AffineForm.seeded(centre, rad, np.eye(n)),
            Interval(v_mid),
            Interval(a_mid),
            damping=False,
        )
        affine = [f.enclosure() for f in forms]
        for k in range(C):
            for _ in range(25):
                q = centre[:, k] + rng.uniform(-radius, radius, n)
                v = v_mid[:, k]
                tau = _drake_tau(plant, ctx, forces, q, v, a_mid[:, k]) - rnea.damping * v
                assert np.all(ball_point.lo[:, k] <= tau) and np.all(tau <= ball_point.hi[:, k])
                for i in range(n):
                    assert affine[i].lo[k] <= tau[i] <= affine[i].hi[k]
                vb = rng.uniform(-2.0, 2.0, n)
                tau_b = _drake_tau(plant, ctx, forces, q, vb, a_mid[:, k]) - rnea.damping * vb
                assert np.all(ball_box.lo[:, k] <= tau_b) and np.all(tau_b <= ball_box.hi[:, k])
        if radius == np.pi and name != "double_pendulum":
            # Not vacuous: over a full turn the ball is far tighter than naive intervals.
            naive = rnea.torque(
                Interval(centre - rad, centre + rad), V_box, Interval(a_mid), damping=False
            )
            assert np.median(ball_box.width) < 0.2 * np.median(naive.width)


def test_cell_scale_is_sound_at_sampled_states():
    plant = _plant("double_pendulum")
    lo, hi = np.array([[-0.6], [-0.6]]), np.array([[0.0], [0.6]])
    bounds = StructuredTorqueBounds(plant, [0, 1], [0, 1], lo[:, 0], hi[:, 0], [2.0, 2.0])
    d = np.array([1.0, 1.0])
    effort = np.array([25.0, 10.0])
    s = float(bounds.cell_scales(lo, hi, d, -effort, effort)[0][0])
    assert s > 0.0
    ctx, forces = plant.CreateDefaultContext(), MultibodyForces(plant)
    rng = np.random.default_rng(0)
    for _ in range(500):
        q = rng.uniform(lo[:, 0], hi[:, 0])
        v = rng.uniform(-2.0, 2.0, 2)
        for signs in ([1, 1], [1, -1], [-1, 1], [-1, -1]):
            tau = _drake_tau(plant, ctx, forces, q, v, s * d * np.array(signs))
            assert np.all(np.abs(tau) <= effort)


def _prismatic_revolute_plant():
    """A slider (prismatic along an oblique axis) carrying a revolute link with an offset
    mass, plus a damped joint: the prismatic path of every enclosure."""
    plant = MultibodyPlant(0.0)
    cart = plant.AddRigidBody("cart", SpatialInertia.SolidBoxWithMass(2.0, 0.2, 0.1, 0.1))
    link = plant.AddRigidBody(
        "link", SpatialInertia.SolidCylinderWithMass(1.0, 0.05, 0.6, [0.0, 0.0, 1.0])
    )
    tilt = RigidTransform(RollPitchYaw(0.3, -0.2, 0.1), [0.1, 0.0, 0.2])
    plant.AddJoint(
        PrismaticJoint(
            "slide", plant.world_frame(), cart.body_frame(), [1.0, 0.0, 0.0], damping=0.5
        )
    )
    frame = plant.AddFrame(FixedOffsetFrame("pivot", cart.body_frame(), tilt))
    plant.AddJoint(RevoluteJoint("hinge", frame, link.body_frame(), [0.0, 1.0, 0.0], damping=0.2))
    plant.Finalize()
    return plant


def test_prismatic_joints_are_enclosed_by_every_representation():
    plant = _prismatic_revolute_plant()
    rnea = IntervalInverseDynamics(plant)
    ctx, forces = plant.CreateDefaultContext(), MultibodyForces(plant)
    rng = np.random.default_rng(8)
    C = 8
    centre = rng.uniform(-1.0, 1.0, size=(2, C))
    rad = np.full((2, C), 0.2)
    v_mid, a_mid = rng.normal(size=(2, 2, C))
    ball = rnea.torque_ball(centre, rad, Interval(v_mid), Interval(a_mid))
    forms = rnea.torque_affine(
        AffineForm.seeded(centre, rad, np.eye(2)), Interval(v_mid), Interval(a_mid), damping=False
    )
    natural = rnea.torque(Interval(centre - rad, centre + rad), Interval(v_mid), Interval(a_mid))
    for k in range(C):
        for _ in range(40):
            q = centre[:, k] + rng.uniform(-0.2, 0.2, 2)
            tau = _drake_tau(plant, ctx, forces, q, v_mid[:, k], a_mid[:, k])
            undamped = tau - rnea.damping * v_mid[:, k]
            tol = 1e-12 * (1.0 + np.abs(tau).max())  # Drake's own float rounding
            assert np.all(natural.lo[:, k] - tol <= tau) and np.all(tau <= natural.hi[:, k] + tol)
            assert np.all(ball.lo[:, k] - tol <= undamped)
            assert np.all(undamped <= ball.hi[:, k] + tol)
            for i in range(2):
                e = forms[i].enclosure()
                assert e.lo[k] - tol <= undamped[i] <= e.hi[k] + tol
    np.testing.assert_allclose(rnea.damping, [0.5, 0.2])
