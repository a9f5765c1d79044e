"""Closed-form kinematics and object-level dynamics of the hand against Drake's MultibodyPlant."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from robust_dexterity.models.hand import (
    Q_EQ,
    Q_IC2,
    XO_EQ,
    XO_IC2,
    HandGeometry,
    add_hand_and_object,
    set_hand_state,
)
from robust_dexterity.synthesis.grasp import grasp_map
from robust_dexterity.synthesis.hand_dynamics import (
    contact_point_jacobian,
    control_torques,
    equilibrium_torques,
    finger_bias,
    finger_gravity,
    finger_mass_matrix,
    fingertip_centres,
    grasp_centre_targets,
    grasp_closure_state,
    hand_jacobian,
    inverse_kinematics,
    object_acceleration,
    object_level_gravity,
    object_level_terms,
    world_grasp_map,
)

GRAVITY = HandGeometry(gravity_in_plane=9.81)
KV = JacobianWrtVariable.kV


def _plant(geometry):
    plant = MultibodyPlant(0.0)
    handles = add_hand_and_object(plant, geometry)
    plant.Finalize()
    return plant, handles, plant.CreateDefaultContext()


@pytest.fixture(scope="module", params=[HandGeometry(), GRAVITY], ids=["planar", "gravity"])
def drake(request):
    return request.param, *_plant(request.param)


def _random_poses(rng, n):
    """Object poses around the paper's operating region (all are grasps)."""
    return np.column_stack(
        [
            XO_EQ[0] + rng.uniform(-0.006, 0.006, n),
            rng.uniform(0.0365, 0.0665, n),
            rng.uniform(-0.15, 0.15, n),
        ]
    )


def _velocity_indices(handles):
    fingers = [j.velocity_start() for j in handles.finger_joints]
    obj = handles.object_joint.velocity_start()
    return np.array(fingers), np.arange(obj, obj + 3)


def _contact_points_in_distal(plant, context, handles, geometry, theta):
    """Finger contact points (material points of the distal links) in the distal body frames."""
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    normals = np.array([[1.0, 0.0], [-1.0, 0.0]])
    points = []
    for i, frame in enumerate(handles.fingertip_frames):
        centre = frame.CalcPoseInWorld(context).translation()
        p_w = centre.copy()
        p_w[:2] -= geometry.fingertip_radius * rot @ normals[i]
        body = handles.fingertip_bodies[i]
        points.append(body.body_frame().CalcPoseInWorld(context).inverse() @ p_w)
    return points


def test_inverse_kinematics_recovers_the_paper_grasps():
    np.testing.assert_allclose(inverse_kinematics(XO_EQ), Q_EQ, atol=1e-8)
    np.testing.assert_allclose(inverse_kinematics(XO_IC2), Q_IC2, atol=1e-8)


def test_inverse_kinematics_round_trip_batched():
    rng = np.random.default_rng(0)
    x_o = _random_poses(rng, 500)
    delta = rng.uniform(-0.004, 0.005, 500)
    q = inverse_kinematics(x_o, delta)
    assert q.shape == (500, 4)
    np.testing.assert_allclose(fingertip_centres(q), grasp_centre_targets(x_o, delta), atol=1e-12)
    assert (q[:, [1, 3]] > 0).all()  # the elbow branch of q_eq


def test_inverse_kinematics_rejects_bad_input():
    with pytest.raises(ValueError, match="no grasp"):
        inverse_kinematics([0.0, 0.30, 0.0])  # far above the hand
    with pytest.raises(ValueError, match="NaN"):
        inverse_kinematics([np.nan, 0.05, 0.0])
    with pytest.raises(ValueError, match="Delta"):
        inverse_kinematics(XO_EQ, delta=0.01)
    with pytest.raises(ValueError, match="last dimension 3"):
        inverse_kinematics([0.0, 0.05])


def test_mass_matrix_bias_and_gravity_match_drake(drake):
    geometry, plant, handles, context = drake
    fingers, obj = _velocity_indices(handles)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q, q_dot = rng.uniform(-2.0, 2.0, 4), rng.uniform(-3.0, 3.0, 4)
        set_hand_state(plant, context, handles, q, XO_EQ, q_dot, np.zeros(3))
        m = plant.CalcMassMatrix(context)
        np.testing.assert_allclose(
            finger_mass_matrix(q, geometry), m[np.ix_(fingers, fingers)], atol=1e-14
        )
        np.testing.assert_allclose(
            m[np.ix_(obj, obj)],
            np.diag([geometry.object_mass] * 2 + [geometry.object_inertia]),
            atol=1e-14,
        )
        bias = plant.CalcBiasTerm(context)
        np.testing.assert_allclose(finger_bias(q, q_dot, geometry), bias[fingers], atol=1e-13)
        tau_g = plant.CalcGravityGeneralizedForces(context)
        np.testing.assert_allclose(finger_gravity(q, geometry), tau_g[fingers], atol=1e-13)
        assert np.allclose(
            tau_g[obj], [0.0, -geometry.object_mass * geometry.gravity_in_plane, 0.0]
        )


def test_contact_jacobian_matches_drake():
    geometry, (plant, handles, context) = HandGeometry(), _plant(HandGeometry())
    fingers, _ = _velocity_indices(handles)
    rng = np.random.default_rng(2)
    x_o = _random_poses(rng, 10)
    for pose in x_o:
        q = inverse_kinematics(pose)
        set_hand_state(plant, context, handles, q, pose)
        points = _contact_points_in_distal(plant, context, handles, geometry, pose[2])
        jp = contact_point_jacobian(q, pose[2])
        for i, body in enumerate(handles.fingertip_bodies):
            j = plant.CalcJacobianTranslationalVelocity(
                context, KV, body.body_frame(), points[i], plant.world_frame(), plant.world_frame()
            )
            np.testing.assert_allclose(jp[2 * i : 2 * i + 2], j[:2][:, fingers], atol=1e-14)


def test_eq2_holds_on_the_drake_model():
    """Joint rates from J_h q_dot = G^T x_o_dot move the finger contact points exactly with the
    object's contact points (sticking contact), measured on the Drake plant."""
    geometry, (plant, handles, context) = HandGeometry(), _plant(HandGeometry())
    rng = np.random.default_rng(3)
    for pose, delta in zip(_random_poses(rng, 10), rng.uniform(-0.004, 0.005, 10), strict=True):
        q = inverse_kinematics(pose, delta)
        x_o_dot = rng.normal(size=3) * [0.05, 0.05, 1.0]
        j_h = hand_jacobian(q, pose)
        q_dot = np.linalg.solve(j_h, world_grasp_map(pose, delta).T @ x_o_dot)
        set_hand_state(plant, context, handles, q, pose, q_dot, x_o_dot)
        points = _contact_points_in_distal(plant, context, handles, geometry, pose[2])
        obj_frame = handles.object_body.body_frame()
        x_wo = obj_frame.CalcPoseInWorld(context)
        v = plant.GetVelocities(context)
        for i, body in enumerate(handles.fingertip_bodies):
            p_w = body.body_frame().CalcPoseInWorld(context) @ points[i]
            j_f = plant.CalcJacobianTranslationalVelocity(
                context, KV, body.body_frame(), points[i], plant.world_frame(), plant.world_frame()
            )
            j_o = plant.CalcJacobianTranslationalVelocity(
                context,
                KV,
                obj_frame,
                x_wo.inverse() @ p_w,
                plant.world_frame(),
                plant.world_frame(),
            )
            np.testing.assert_allclose(j_f @ v, j_o @ v, atol=1e-12)
    # At theta = 0 the world grasp map is the paper's G(delta).
    np.testing.assert_allclose(world_grasp_map(XO_EQ, 0.003), grasp_map(0.003))


def _constrained_drake_acceleration(plant, handles, context, geometry, pose, x_o_dot, tau, delta):
    """Object acceleration of the closed chain from Drake's M, bias, gravity, contact-point
    Jacobians and bias accelerations: [M -A^T; A 0] [v_dot; f] = [tau + tau_g - Cv; -A_dot v]."""
    q = inverse_kinematics(pose, delta)
    j_h = hand_jacobian(q, pose)
    q_dot = np.linalg.solve(j_h, world_grasp_map(pose, delta).T @ x_o_dot)
    set_hand_state(plant, context, handles, q, pose, q_dot, x_o_dot)
    fingers, obj = _velocity_indices(handles)
    n = plant.num_velocities()
    m = plant.CalcMassMatrix(context)
    rhs = plant.CalcGravityGeneralizedForces(context) - plant.CalcBiasTerm(context)
    rhs[fingers] += tau
    points = _contact_points_in_distal(plant, context, handles, geometry, pose[2])
    obj_frame = handles.object_body.body_frame()
    x_wo = obj_frame.CalcPoseInWorld(context)
    rows, bias = [], []
    world = plant.world_frame()
    for i, body in enumerate(handles.fingertip_bodies):
        p_w = body.body_frame().CalcPoseInWorld(context) @ points[i]
        p_o = x_wo.inverse() @ p_w
        j_f = plant.CalcJacobianTranslationalVelocity(
            context, KV, body.body_frame(), points[i], world, world
        )
        j_o = plant.CalcJacobianTranslationalVelocity(context, KV, obj_frame, p_o, world, world)
        a_f = plant.CalcBiasTranslationalAcceleration(
            context, KV, body.body_frame(), points[i], world, world
        )
        a_o = plant.CalcBiasTranslationalAcceleration(context, KV, obj_frame, p_o, world, world)
        rows.append((j_f - j_o)[:2])
        bias.append((a_f - a_o)[:2, 0])
    a = np.vstack(rows)
    kkt = np.block([[m, -a.T], [a, np.zeros((4, 4))]])
    sol = np.linalg.solve(kkt, np.concatenate([rhs, -np.concatenate(bias)]))
    return sol[:n][obj]


@pytest.mark.parametrize("geometry", [HandGeometry(), GRAVITY], ids=["planar", "gravity"])
def test_object_level_dynamics_match_the_constrained_drake_plant(geometry):
    plant, handles, context = _plant(geometry)
    rng = np.random.default_rng(4)
    for pose, delta in zip(_random_poses(rng, 8), rng.uniform(-0.004, 0.005, 8), strict=True):
        x_o_dot = rng.normal(size=3) * [0.05, 0.05, 1.0]
        tau = rng.normal(size=4) * 0.05
        expected = _constrained_drake_acceleration(
            plant, handles, context, geometry, pose, x_o_dot, tau, delta
        )
        got = object_acceleration(pose, x_o_dot, tau, delta, geometry)
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())


def test_mass_matrix_is_the_kinetic_energy_metric():
    plant, handles, context = _plant(HandGeometry())
    rng = np.random.default_rng(5)
    for pose in _random_poses(rng, 5):
        terms = object_level_terms(pose)
        x_o_dot = rng.normal(size=3)
        set_hand_state(plant, context, handles, terms.q, pose, terms.Gamma @ x_o_dot, x_o_dot)
        assert plant.CalcKineticEnergy(context) == pytest.approx(
            0.5 * x_o_dot @ terms.M @ x_o_dot, rel=1e-12
        )
        np.testing.assert_allclose(terms.M, terms.M.T, atol=1e-15)
        assert np.linalg.eigvalsh(terms.M).min() > 0


def test_coriolis_matrix_reproduces_the_bias():
    rng = np.random.default_rng(6)
    x_o = _random_poses(rng, 50)
    x_o_dot = rng.normal(size=(50, 3))
    terms = object_level_terms(x_o, x_o_dot, rng.uniform(-0.004, 0.005, 50))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", terms.C, x_o_dot), terms.Cv, atol=1e-15)


def test_control_map_produces_the_commanded_wrench_at_delta_zero():
    rng = np.random.default_rng(7)
    u = rng.normal(size=3) * [0.5, 0.5, 0.01]
    q = inverse_kinematics(XO_EQ)
    terms = object_level_terms(XO_EQ)
    tau = control_torques(q, XO_EQ, u, lam=2.0)
    # Gamma^T tau = G J_h^{-T} tau is the object wrench: u plus G N_G lambda = u.
    np.testing.assert_allclose(terms.Gamma.T @ tau, u, atol=1e-12)


def test_equilibrium_torques_hold_the_object():
    rng = np.random.default_rng(8)
    for geometry in (HandGeometry(), GRAVITY):
        x_o = _random_poses(rng, 20)
        delta = rng.uniform(-0.004, 0.005, 20)
        tau = equilibrium_torques(x_o, delta, 1.5, geometry)
        acc = object_acceleration(x_o, np.zeros_like(x_o), tau, delta, geometry)
        np.testing.assert_allclose(acc, 0.0, atol=1e-9)
    with pytest.raises(ValueError, match="normal_force"):
        equilibrium_torques(XO_EQ, 0.0, -1.0)


def _closed_loop_rhs(x, u, tau_star, j_h_star, delta, geometry=None):
    """f(x, u) with tau = tau* + J_h(q*)^T G_hat^+ u (the input map of B)."""
    from robust_dexterity.synthesis.grasp import G_HAT_PINV

    geometry = HandGeometry() if geometry is None else geometry
    tau = tau_star + j_h_star.T @ G_HAT_PINV @ u
    acc = object_acceleration(x[:3], x[3:], tau, delta, geometry)
    return np.concatenate([x[3:], acc])


@pytest.mark.parametrize("geometry", [HandGeometry(), GRAVITY], ids=["planar", "gravity"])
def test_linearize_matches_central_differences(geometry):
    from robust_dexterity.synthesis.hand_dynamics import OperatingPoints, linearize

    rng = np.random.default_rng(9)
    poses = _random_poses(rng, 4)
    deltas = rng.uniform(-0.004, 0.005, 4)
    taus = equilibrium_torques(poses, deltas, 1.3, geometry) + rng.normal(size=(4, 4)) * 0.01
    a, b, v = linearize(OperatingPoints(poses, taus, deltas), geometry)
    for k in range(4):
        x_star = np.concatenate([poses[k], np.zeros(3)])
        j_h = hand_jacobian(inverse_kinematics(poses[k], deltas[k], geometry), poses[k], geometry)
        steps = np.array([1e-6, 1e-6, 1e-5, 1e-4, 1e-4, 1e-3])
        a_fd = np.zeros((6, 6))
        for j in range(6):
            e = np.zeros(6)
            e[j] = steps[j]
            plus = _closed_loop_rhs(x_star + e, np.zeros(3), taus[k], j_h, deltas[k], geometry)
            minus = _closed_loop_rhs(x_star - e, np.zeros(3), taus[k], j_h, deltas[k], geometry)
            a_fd[:, j] = (plus - minus) / (2 * steps[j])
        b_fd = np.zeros((6, 3))
        for j in range(3):
            e = np.zeros(3)
            e[j] = 1e-3
            plus = _closed_loop_rhs(x_star, e, taus[k], j_h, deltas[k], geometry)
            minus = _closed_loop_rhs(x_star, -e, taus[k], j_h, deltas[k], geometry)
            b_fd[:, j] = (plus - minus) / 2e-3
        np.testing.assert_allclose(a[k], a_fd, rtol=1e-5, atol=1e-6 * np.abs(a[k]).max())
        np.testing.assert_allclose(b[k], b_fd, rtol=1e-7, atol=1e-9 * np.abs(b[k]).max())
        f_star = _closed_loop_rhs(x_star, np.zeros(3), taus[k], j_h, deltas[k], geometry)
        x_eq = np.concatenate([XO_EQ, np.zeros(3)])
        np.testing.assert_allclose(v[k], f_star + a[k] @ (x_eq - x_star), rtol=1e-10, atol=1e-10)


def test_linearize_rejects_bad_points():
    from robust_dexterity.synthesis.hand_dynamics import OperatingPoints, linearize

    with pytest.raises(ValueError, match="Delta"):
        OperatingPoints([XO_EQ], [np.zeros(4)], [0.006])
    with pytest.raises(ValueError, match="NaN"):
        OperatingPoints([[np.nan, 0.05, 0.0]], [np.zeros(4)], [0.0])
    with pytest.raises(ValueError, match="batch sizes"):
        OperatingPoints([XO_EQ, XO_EQ], [np.zeros(4)], [0.0])
    with pytest.raises(ValueError, match="no grasp"):
        linearize(OperatingPoints([[0.0, 0.3, 0.0]], [np.zeros(4)], [0.0]))


def test_object_pose_from_joints_inverts_the_grasp_closure():
    from robust_dexterity.synthesis.hand_dynamics import object_pose_from_joints

    np.testing.assert_allclose(object_pose_from_joints(Q_EQ), XO_EQ, atol=1e-9)
    np.testing.assert_allclose(object_pose_from_joints(Q_IC2), XO_IC2, atol=1e-9)
    rng = np.random.default_rng(13)
    x_o = _random_poses(rng, 300)
    delta = rng.uniform(-0.004, 0.005, 300)
    np.testing.assert_allclose(
        object_pose_from_joints(inverse_kinematics(x_o, delta), delta), x_o, atol=1e-12
    )
    with pytest.raises(ValueError, match="admits no grasp"):
        object_pose_from_joints(Q_EQ + np.array([0.1, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="NaN"):
        object_pose_from_joints([np.nan, 1.0, 1.0, 1.0])


def test_plant_contact_jacobian_equals_the_closed_form():
    from robust_dexterity.models.hand import plant_contact_jacobian

    plant, handles, context = _plant(HandGeometry())
    rng = np.random.default_rng(14)
    for pose in _random_poses(rng, 5):
        q = inverse_kinematics(pose)
        set_hand_state(plant, context, handles, q, pose)
        np.testing.assert_allclose(
            plant_contact_jacobian(plant, context, handles, pose[2]),
            hand_jacobian(q, pose),
            atol=1e-14,
        )


@settings(max_examples=400, deadline=None)
@given(
    x=st.floats(-0.040, 0.004),
    y=st.floats(0.0365, 0.0665),
    theta=st.floats(-0.6, 0.6),
    delta=st.floats(-0.004, 0.005),
    rates=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
)
def test_grasp_closure_properties(x, y, theta, delta, rates):
    """For any pose of the operating region: IK and the forward map invert each other, eq. (2)
    holds with q_dot = Gamma x_o_dot, Gamma^T is the transpose of the velocity map (power
    balance: tau . q_dot = (Gamma^T tau) . x_o_dot), and ``grasp_closure_state`` is the hand state
    of ``object_level_terms``."""
    from robust_dexterity.synthesis.hand_dynamics import object_pose_from_joints

    x_o = np.array([x, y, theta])
    q = inverse_kinematics(x_o, delta)
    np.testing.assert_allclose(object_pose_from_joints(q, delta), x_o, atol=1e-11)
    terms = object_level_terms(x_o, np.array(rates), delta)
    x_o_dot = np.array(rates)
    np.testing.assert_allclose(
        terms.J_h @ terms.q_dot, terms.G_w.T @ x_o_dot, atol=1e-12 * (1 + np.abs(x_o_dot).max())
    )
    tau = np.array([0.1, -0.2, 0.05, 0.3])
    assert tau @ terms.q_dot == pytest.approx((terms.Gamma.T @ tau) @ x_o_dot, abs=1e-14)
    # The hand state alone (the implemented-loop poles' flow) is the same, bit for bit.
    q_alone, q_dot_alone = grasp_closure_state(x_o, x_o_dot, delta)
    assert np.array_equal(q_alone, terms.q) and np.array_equal(q_dot_alone, terms.q_dot)


def test_object_level_gravity_is_the_n_of_eq_1():
    """The controller's gravity feedforward equals N of the full object-level terms, and is zero
    without gravity in the hand plane."""
    x_o = np.array([XO_EQ, XO_IC2])
    with_gravity = HandGeometry(gravity_in_plane=9.81)
    n = object_level_gravity(x_o, 0.002, with_gravity)
    np.testing.assert_allclose(n, object_level_terms(x_o, None, 0.002, with_gravity).N, atol=1e-12)
    # N is minus the generalized gravity force: positive along y, as gravity pulls along -y.
    assert np.all(n[:, 1] > 0.0)
    np.testing.assert_allclose(object_level_gravity(x_o, 0.0, HandGeometry()), 0.0, atol=1e-15)
