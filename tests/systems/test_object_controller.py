"""The object-level controller: outputs equal eq. (3)/(15) on fixed inputs, the estimate inverts
the grasp closure, the cone QP matches MathematicalProgram, bad parameters are refused."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from pydrake.systems.analysis import Simulator
from robust_dexterity.models.hand import Q_EQ, XO_EQ, HandGeometry
from robust_dexterity.synthesis.grasp import G_HAT_PINV, N_G_HAT
from robust_dexterity.synthesis.hand_dynamics import hand_jacobian, inverse_kinematics
from robust_dexterity.systems.object_controller import (
    ObjectControllerParams,
    ObjectStateFeedback,
    contact_shifts,
    estimate_object_state,
    estimated_grasp_map,
    internal_force,
)
from robust_dexterity.systems.object_controller_kernel import OK, QP_INFEASIBLE

GEOMETRY = HandGeometry()
GAIN = np.array(
    [
        [2.5, 0.1, 0.02, 0.8, 0.0, 0.001],
        [-0.1, 3.5, 0.0, 0.0, 1.1, 0.0],
        [0.01, 0.0, 0.0012, 0.0, 0.0, 0.0004],
    ]
)


def _fixed_output(params, hand_state, reference):
    system = ObjectStateFeedback(params)
    context = system.CreateDefaultContext()
    system.GetInputPort("hand_state").FixValue(context, hand_state)
    system.GetInputPort("reference").FixValue(context, reference)
    # Initialization computes the first held command (and the rolling origin); one periodic tick
    # later the same fixed inputs give the same command.
    simulator = Simulator(system, context)
    simulator.Initialize()
    first = system.GetOutputPort("joint_torque").Eval(context).copy()
    simulator.AdvanceTo(params.control_period)
    np.testing.assert_allclose(
        system.GetOutputPort("joint_torque").Eval(context), first, rtol=1e-12
    )
    return {
        name: system.GetOutputPort(name).Eval(context)
        for name in ("joint_torque", "object_estimate", "contact_force_command", "internal_force")
    }


@pytest.mark.parametrize("rolling", [False, True])
def test_output_equals_the_formula_on_fixed_inputs(rolling):
    x_o = XO_EQ + np.array([0.002, -0.003, 0.04])
    q = inverse_kinematics(x_o)
    v = np.array([0.1, -0.2, 0.05, 0.3])
    reference = np.array([-0.03, 0.06, -0.1, 0.01, 0.0, -0.05])
    params = ObjectControllerParams(
        gain=GAIN, internal_force="fixed", rolling_contacts=rolling, normal_force=0.5
    )
    out = _fixed_output(params, np.concatenate([q, v]), reference)
    # At the first tick the rolling origin is this very state: no shift yet (the pose is the fixed
    # closure's, G_hat = G(0)), but the rates already include the rolling.
    origin = (q, estimate_object_state(q, v, GEOMETRY)[2]) if rolling else None
    x_hat = estimate_object_state(q, v, GEOMETRY, origin)
    np.testing.assert_allclose(out["object_estimate"], x_hat, atol=1e-12)
    np.testing.assert_allclose(x_hat[:3], x_o, atol=1e-9)  # the closure is inverted exactly
    x_tilde = np.concatenate([x_hat[:3] - XO_EQ, x_hat[3:]])
    e = GAIN[:, :3] @ (reference[:3] - XO_EQ) + GAIN[:, 3:] @ reference[3:]
    u = e - GAIN @ x_tilde  # eq. (15) with the prefilter
    lam = 0.5 / N_G_HAT[1, 0]
    c, s = math.cos(x_hat[2]), math.sin(x_hat[2])
    u_body = np.array([c * u[0] + s * u[1], -s * u[0] + c * u[1], u[2]])  # u is a world wrench
    f = G_HAT_PINV @ u_body + lam * N_G_HAT[:, 0]
    tau = hand_jacobian(q, x_hat[:3]).T @ f  # eq. (3)
    np.testing.assert_allclose(out["contact_force_command"], f, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out["joint_torque"], tau, rtol=1e-10, atol=1e-12)
    assert out["internal_force"][0] == pytest.approx(lam)


def test_estimate_velocity_is_the_derivative_of_the_pose_estimate():
    rng = np.random.default_rng(3)
    origin = (Q_EQ, 0.0)
    for _ in range(20):
        q = Q_EQ + rng.normal(0, 0.05, 4)
        v = rng.normal(0, 0.5, 4)
        h = 1e-6
        for rolling in (None, origin):
            x = estimate_object_state(q, v, GEOMETRY, rolling)
            numeric = (
                estimate_object_state(q + h * v, v, GEOMETRY, rolling)[:3]
                - estimate_object_state(q - h * v, v, GEOMETRY, rolling)[:3]
            ) / (2 * h)
            np.testing.assert_allclose(x[3:], numeric, atol=1e-7)


def _rolled_grasp(x_o, origin):
    """Joint angles that grasp the object at x_o after rolling from ``origin`` = (q_0, theta_0 = 0,
    no shift): the shifts depend on q through the distal rotations, so iterate (rho << r0)."""
    shifts = np.zeros(2)
    for _ in range(60):
        c, s = math.cos(x_o[2]), math.sin(x_o[2])
        # Contact 1 shifted by s_1 and contact 2 by s_2 = the IK of the pose moved by s_1 along the
        # object's y with contact-2 offset delta = s_1 - s_2.
        moved = x_o + np.array([-s * shifts[0], c * shifts[0], 0.0])
        q = inverse_kinematics(moved, shifts[0] - shifts[1])
        shifts = contact_shifts(q, x_o[2], origin, GEOMETRY)
    return q, shifts


def test_rolling_estimate_recovers_a_rolled_grasp():
    rng = np.random.default_rng(5)
    origin = (Q_EQ, 0.0)
    for _ in range(10):
        x_o = XO_EQ + rng.uniform([-0.01, -0.01, -0.1], [0.01, 0.01, 0.1])
        q, shifts = _rolled_grasp(x_o, origin)
        estimate = estimate_object_state(q, np.zeros(4), GEOMETRY, origin)
        np.testing.assert_allclose(estimate[:3], x_o, atol=1e-9)
        # The fixed-contact closure misreads the rolling as rotation.
        fixed = estimate_object_state(q, np.zeros(4), GEOMETRY)
        assert abs(fixed[2] - x_o[2]) > 0.5 * abs(shifts[0] - shifts[1]) / 0.045


@settings(max_examples=300, deadline=None)
@given(
    s1=st.floats(-0.006, 0.006),
    s2=st.floats(-0.006, 0.006),
    u=st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3),
)
def test_estimated_grasp_map_squeeze_is_internal(s1, s2, u):
    g, g_pinv, null = estimated_grasp_map((s1, s2), GEOMETRY.r0)
    np.testing.assert_allclose(g @ null, 0.0, atol=1e-12)
    np.testing.assert_allclose(g @ (g_pinv @ np.array(u)), u, atol=1e-10)
    assert null[1] > 0 and null[3] > 0 and null[1] == pytest.approx(null[3])


@settings(max_examples=200, deadline=None)
@given(
    f=st.lists(st.floats(-0.3, 0.3), min_size=4, max_size=4),
    shift=st.floats(-0.004, 0.004),
)
@example(f=[0.0, 0.0, 0.17103826395451255, 0.10546875], shift=0.0)  # a cone constraint 2.4e-5 off
def test_cone_qp_closed_form_matches_mathematical_program(f, shift):
    from pydrake.solvers import MathematicalProgram, Solve

    params = ObjectControllerParams(gain=GAIN)
    _, _, null = estimated_grasp_map((shift, -shift), GEOMETRY.r0)
    f = np.array(f)
    lam = internal_force(f, params, null)
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(1, "lambda")[0]
    mu_c = params.cone_margin * params.friction
    for i in range(2):
        t = f[2 * i] + null[2 * i] * x
        n = f[2 * i + 1] + null[2 * i + 1] * x
        prog.AddLinearConstraint(t - mu_c * n <= 0)
        prog.AddLinearConstraint(-t - mu_c * n <= 0)
        prog.AddLinearConstraint(n >= params.min_normal_force)
    target = params.normal_force / null[1]
    prog.AddQuadraticCost((x - target) ** 2)
    result = Solve(prog)
    assert result.is_success()
    solved = result.GetSolution(x)
    # The closed form is the exact optimum: feasible (below) and at least as good as the solver's
    # point, which an interior-point method keeps up to ~1e-5 away from a nearly active
    # constraint (seen: slack 2.4e-5, the solver 1.5e-5 off with cost 2e-10 above the exact 0).
    assert (lam - target) ** 2 <= (solved - target) ** 2 + 1e-8
    assert lam == pytest.approx(solved, abs=1e-4)
    commanded = f + lam * null
    for i in range(2):
        assert abs(commanded[2 * i]) <= mu_c * commanded[2 * i + 1] + 1e-9
        assert commanded[2 * i + 1] >= params.min_normal_force - 1e-9


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match=r"\(3, 6\)"):
        ObjectControllerParams(gain=np.zeros((3, 7)))
    with pytest.raises(ValueError, match="internal_force"):
        ObjectControllerParams(gain=GAIN, internal_force="magic")
    with pytest.raises(ValueError, match="reference_size"):
        ObjectControllerParams(gain=GAIN, reference_size=4)
    with pytest.raises(ValueError, match="control_period"):
        ObjectControllerParams(gain=GAIN, control_period=0.0)
    with pytest.raises(
        ValueError, match=r"control_offset=0\.001 s must lie in \[0, control_period"
    ):
        ObjectControllerParams(gain=GAIN, control_offset=1e-3)


def test_wrench_feedforward_adds_to_u_before_the_cone_qp():
    """A feed-forward wrench w moves the commanded contact forces by G^+ R^T w; a tangential load
    the nominal squeeze cannot hold in the cones makes the QP raise the squeeze until it can."""
    x_o = XO_EQ + np.array([0.001, 0.0, 0.1])
    hand_state = np.concatenate([inverse_kinematics(x_o), np.zeros(4)])
    reference = np.concatenate([x_o, np.zeros(3)])
    wrench = np.array([0.2, -1.5, 0.0])  # N, N, N m in the hand frame: mostly along the faces
    results = {}
    for strategy in ("fixed", "cone_qp"):
        params = ObjectControllerParams(
            gain=GAIN, internal_force=strategy, rolling_contacts=False, wrench_feedforward=True
        )
        outputs = {}
        for name, feedforward in (("without", np.zeros(3)), ("with", wrench)):
            system = ObjectStateFeedback(params)
            context = system.CreateDefaultContext()
            system.GetInputPort("hand_state").FixValue(context, hand_state)
            system.GetInputPort("reference").FixValue(context, reference)
            system.GetInputPort("wrench_feedforward").FixValue(context, feedforward)
            Simulator(system, context).Initialize()
            outputs[name] = {
                port: system.GetOutputPort(port).Eval(context).copy()
                for port in ("contact_force_command", "internal_force")
            }
        results[strategy] = (params, outputs)
    params, fixed = results["fixed"]
    loaded = fixed["with"]["contact_force_command"]
    c, s = math.cos(x_o[2]), math.sin(x_o[2])
    body = np.array([c * wrench[0] + s * wrench[1], -s * wrench[0] + c * wrench[1], wrench[2]])
    np.testing.assert_allclose(
        loaded - fixed["without"]["contact_force_command"], G_HAT_PINV @ body, atol=1e-9
    )
    params, cone = results["cone_qp"]
    assert cone["with"]["internal_force"][0] > 5 * cone["without"]["internal_force"][0]
    mu_c = params.cone_margin * params.friction
    f = cone["with"]["contact_force_command"]
    for i in range(2):
        assert abs(f[2 * i]) <= mu_c * f[2 * i + 1] + 1e-9
    # ... and only as far as needed: one tangential constraint is active.
    assert min(mu_c * f[2 * i + 1] - abs(f[2 * i]) for i in range(2)) == pytest.approx(0, abs=1e-9)


def test_ports_and_rate():
    params = ObjectControllerParams(gain=GAIN, reference_size=3, use_object_sensor=True)
    system = ObjectStateFeedback(params)
    assert system.GetInputPort("hand_state").size() == 8
    assert system.GetInputPort("reference").size() == 3
    assert system.GetInputPort("object_state").size() == 6
    assert system.GetOutputPort("joint_torque").size() == 4
    attribute = system.GetUniquePeriodicDiscreteUpdateAttribute()
    assert attribute.period_sec() == pytest.approx(1e-3)
    assert attribute.offset_sec() == 0.0
    assert not system.HasInputPort("wrench_feedforward")
    shifted = ObjectStateFeedback(
        ObjectControllerParams(gain=GAIN, control_offset=5e-4, wrench_feedforward=True)
    )
    assert shifted.GetInputPort("wrench_feedforward").size() == 3
    assert shifted.GetUniquePeriodicDiscreteUpdateAttribute().offset_sec() == pytest.approx(5e-4)


def _compiled_tick(fast, q, v, reference, origin=None, feedforward=None):
    """The compiled kernel itself (no fallback to control_law): (status, its four outputs)."""
    from robust_dexterity.systems import object_controller as oc
    from robust_dexterity.systems import object_controller_kernel as kernel

    packed = oc._NO_ORIGIN
    if origin is not None:
        packed = np.append(np.asarray(origin[0], dtype=float), origin[1])
        packed.setflags(write=False)  # as the discrete state gives it
    extra = oc._NO_FEEDFORWARD if feedforward is None else np.array(feedforward, dtype=float)
    outputs = (np.empty(4), np.empty(6), np.empty(4), np.empty(1))
    hand = np.concatenate([q, v])
    status = kernel.tick(hand, np.array(reference, float), packed, extra, fast._constants, *outputs)
    return status, outputs


@pytest.mark.parametrize("rolling", [True, False])
@pytest.mark.parametrize("reference_size", [3, 6])
def test_fast_tick_equals_the_reference_law(rolling, reference_size):
    # The per-tick fast path of ObjectStateFeedback against control_law on 300 random states
    # around the grasp (whatever the hand's geometry is), half with a wrench feed-forward.
    from robust_dexterity.systems.object_controller import _FastLaw, control_law

    rng = np.random.default_rng(7)
    params = ObjectControllerParams(gain=GAIN, reference_size=reference_size)
    fast = _FastLaw(params)
    for _ in range(300):
        q = Q_EQ + rng.normal(scale=0.05, size=4)
        v = rng.normal(scale=0.3, size=4)
        ref = np.concatenate([XO_EQ + rng.normal(scale=0.01, size=3), rng.normal(size=3)])
        ref = ref[:reference_size]
        origin = (Q_EQ + rng.normal(scale=0.02, size=4), float(rng.normal(scale=0.05)))
        origin = origin if rolling else None
        feedforward = rng.normal(scale=0.1, size=3) if rng.uniform() < 0.5 else None
        want = control_law(q, v, ref, params, None, origin, feedforward)
        got = fast(q, v, ref, None, origin, feedforward)
        for a, b in zip(got, want, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-13)
        # ... and the compiled kernel computed it (no fallback to control_law).
        status, outputs = _compiled_tick(fast, q, v, ref, origin, feedforward)
        assert status == OK
        for a, b in zip(outputs, want, strict=True):
            np.testing.assert_allclose(np.ravel(a), np.ravel(b), rtol=1e-12, atol=1e-13)


def test_fast_tick_raises_the_reference_error_when_the_cone_qp_is_infeasible():
    # With little friction most rolled grasps leave no feasible squeeze: the compiled tick must
    # then raise what control_law raises, and agree with it where the QP is feasible.
    from robust_dexterity.systems.object_controller import _FastLaw, control_law

    rng = np.random.default_rng(11)
    params = ObjectControllerParams(gain=GAIN, friction=0.02)
    fast = _FastLaw(params)
    infeasible = 0
    for _ in range(100):
        q = Q_EQ + rng.normal(scale=0.05, size=4)
        v = rng.normal(scale=0.3, size=4)
        ref = np.concatenate([XO_EQ + rng.normal(scale=0.01, size=3), rng.normal(size=3)])
        origin = (Q_EQ + rng.normal(scale=0.02, size=4), float(rng.normal(scale=0.05)))
        status = _compiled_tick(fast, q, v, ref, origin)[0]
        try:
            want = control_law(q, v, ref, params, None, origin)
        except RuntimeError as err:
            infeasible += 1
            assert status == QP_INFEASIBLE  # the kernel itself saw it
            with pytest.raises(RuntimeError) as raised:
                fast(q, v, ref, None, origin)
            assert str(raised.value) == str(err)
            continue
        assert status == OK
        for a, b in zip(fast(q, v, ref, None, origin), want, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-13)
    assert 10 < infeasible < 90  # both branches are exercised


def test_replaced_params_act_from_the_next_tick():
    """replace_params swaps gain and squeeze for the following ticks (the fast path included):
    the command then equals a controller built with the new parameters; the ports cannot change."""
    x_o = XO_EQ + np.array([0.002, -0.003, 0.04])
    hand_state = np.concatenate([inverse_kinematics(x_o), [0.1, -0.2, 0.05, 0.3]])
    reference = np.array([-0.03, 0.06, -0.1, 0.01, 0.0, -0.05])
    old = ObjectControllerParams(gain=GAIN, internal_force="fixed", normal_force=0.5)
    new = ObjectControllerParams(gain=2.0 * GAIN, internal_force="fixed", normal_force=0.3)
    system = ObjectStateFeedback(old)
    context = system.CreateDefaultContext()
    system.GetInputPort("hand_state").FixValue(context, hand_state)
    system.GetInputPort("reference").FixValue(context, reference)
    simulator = Simulator(system, context)
    simulator.Initialize()
    before = system.GetOutputPort("joint_torque").Eval(context).copy()
    system.replace_params(new)
    simulator.AdvanceTo(new.control_period)
    after = system.GetOutputPort("joint_torque").Eval(context)
    expected = _fixed_output(new, hand_state, reference)["joint_torque"]
    assert np.abs(after - before).max() > 1e-3  # the swap changed the command
    np.testing.assert_allclose(after, expected, rtol=1e-12, atol=1e-14)
    with pytest.raises(ValueError, match="reference_size"):
        system.replace_params(ObjectControllerParams(gain=GAIN, reference_size=3))
