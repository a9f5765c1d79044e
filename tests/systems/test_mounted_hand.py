"""systems/mounted_hand.py's per-tick fast paths give the reference's values bit for bit: the
stand-in's torque map (J_h from Python floats, then the reference's einsums), ArmComputedTorque's
sample written into the state's storage, MountedHandCompensation's reused buffers; and a whole
stand-in trajectory is the reference's."""

import numpy as np
import pytest
from pydrake.multibody.tree import MultibodyForces
from robust_dexterity.models.hand import Q_EQ, XO_EQ, HandGeometry
from robust_dexterity.sims.arm_hand.diagram import build_arm_hand_diagram, simulate_arm_hand
from robust_dexterity.sims.arm_hand.params import ArmHandParams
from robust_dexterity.synthesis.hand_dynamics import (
    contact_directions_world,
    contact_point_jacobian,
    control_torques,
    hand_jacobian,
    hand_jacobian_factors,
    hand_kinematics_constants,
)
from robust_dexterity.systems.mounted_hand import (
    ArmComputedTorque,
    MountedHandCompensation,
    ObjectPDStandIn,
)


@pytest.fixture(scope="module")
def stand_in():
    params = ArmHandParams(duration=0.1)
    params.hand.controller = "stand_in"
    _, handles = build_arm_hand_diagram(params)
    return handles


def _hand_samples(n, seed=3):
    rng = np.random.default_rng(seed)
    for k in range(n):
        spread = 0.3 if k % 2 else 0.01  # far from and near the grasp
        q = Q_EQ + rng.normal(0.0, spread, 4)
        x_o = XO_EQ + rng.normal(0.0, spread, 3)
        yield q, x_o, rng.normal(0.0, 5.0, 3)


def test_jacobian_factors_are_the_references_bit_for_bit():
    kinematics = hand_kinematics_constants(HandGeometry())
    for q, x_o, _ in _hand_samples(2000):
        d, jp = hand_jacobian_factors(q, x_o[2], kinematics)
        np.testing.assert_array_equal(d, contact_directions_world(x_o[2]))
        np.testing.assert_array_equal(jp, contact_point_jacobian(q, x_o[2]))
        np.testing.assert_array_equal(np.einsum("...ji,...jk->...ik", d, jp), hand_jacobian(q, x_o))


def test_stand_in_torque_map_is_eq3_bit_for_bit(stand_in):
    controller = stand_in.hand_controller
    assert isinstance(controller, ObjectPDStandIn)
    for q, x_o, u in _hand_samples(2000, seed=4):
        np.testing.assert_array_equal(
            controller._control_torques(q, x_o, u),
            control_torques(q, x_o, u, controller._squeeze, controller._geometry),
        )
    # Non-finite inputs raise the reference's error.
    with pytest.raises(ValueError, match="q contains NaN"):
        controller._control_torques(np.full(4, np.nan), XO_EQ, np.zeros(3))
    with pytest.raises(ValueError, match="u contains inf"):
        controller._control_torques(Q_EQ, XO_EQ, np.array([0.0, np.inf, 0.0]))


def _random_states(plant, n, seed=5):
    rng = np.random.default_rng(seed)
    x0 = plant.GetPositionsAndVelocities(plant.CreateDefaultContext())
    for _ in range(n):
        x = x0.copy()
        x[: plant.num_positions()] += rng.uniform(-0.05, 0.05, plant.num_positions())
        x[plant.num_positions() :] = rng.uniform(-0.5, 0.5, plant.num_velocities())
        yield x


def test_arm_computed_torque_sample_and_torque_are_the_references(stand_in):
    plant = stand_in.plant
    arm = stand_in.baxter.velocity_indices
    system = ArmComputedTorque(plant, arm, 1e-3)
    context = system.CreateDefaultContext()
    reference_context = plant.CreateDefaultContext()
    forces = MultibodyForces(plant)
    rng = np.random.default_rng(6)
    n = arm.size
    for x in _random_states(plant, 5):
        a, w = rng.uniform(-2.0, 2.0, n), rng.uniform(-0.5, 0.5, n)
        system.GetInputPort("state").FixValue(context, x)
        system.GetInputPort("acceleration").FixValue(context, a)
        system.GetInputPort("disturbance").FixValue(context, w)
        update = system.EvalUniquePeriodicDiscreteUpdate(context)
        context.SetDiscreteState(update.get_vector(0).get_value())
        # The former update: M[ix_(arm, arm)], the inverse dynamics at vdot = 0, concatenated.
        plant.SetPositionsAndVelocities(reference_context, x)
        M = plant.CalcMassMatrix(reference_context)[np.ix_(arm, arm)]
        plant.CalcForceElementsContribution(reference_context, forces)
        bias = plant.CalcInverseDynamics(
            reference_context, np.zeros(plant.num_velocities()), forces
        )[arm]
        sample = np.concatenate([M.ravel(), bias])
        np.testing.assert_array_equal(context.get_discrete_state(0).value(), sample)
        np.testing.assert_array_equal(
            system.GetOutputPort("arm_actuation").Eval(context),
            sample[: n * n].reshape(n, n) @ (a + w) + sample[n * n :],
        )


def test_compensation_buffers_do_not_leak_between_calls(stand_in):
    """With and without the base acceleration, in any order, the inverse dynamics of a fresh
    computation at the estimate's object coordinates."""
    plant, hand = stand_in.plant, stand_in.hand
    arm = stand_in.baxter.velocity_indices
    compensation = MountedHandCompensation(plant, hand, arm)
    context = plant.CreateDefaultContext()
    forces = MultibodyForces(plant)
    object_q = hand.object_joint.position_start() + np.arange(3)
    object_v = plant.num_positions() + hand.object_joint.velocity_start() + np.arange(3)
    rng = np.random.default_rng(8)
    for k, x in enumerate(_random_states(plant, 6, seed=9)):
        estimate = np.concatenate([XO_EQ + rng.uniform(-0.003, 0.003, 3), rng.normal(0, 0.1, 3)])
        a_arm = None if k % 3 == 2 else rng.uniform(-3.0, 3.0, arm.size)
        x_in = x.copy()
        tau = compensation.generalized_forces(x, estimate, a_arm)
        np.testing.assert_array_equal(x, x_in)  # the caller's state is not written
        x_ref = x.copy()
        x_ref[object_q], x_ref[object_v] = estimate[:3], estimate[3:]
        plant.SetPositionsAndVelocities(context, x_ref)
        vdot = np.zeros(plant.num_velocities())
        if a_arm is not None:
            vdot[arm] = a_arm
        plant.CalcForceElementsContribution(context, forces)
        np.testing.assert_array_equal(tau, plant.CalcInverseDynamics(context, vdot, forces))
    with pytest.raises(RuntimeError, match="non-finite"):
        compensation.generalized_forces(np.full(x.size, np.nan), estimate)


def test_stand_in_trajectory_is_the_references(monkeypatch):
    """A stand-in run with the fast torque map against the same run through
    ``synthesis.hand_dynamics.control_torques`` (identical here; 1e-9 allowed)."""

    def run():
        params = ArmHandParams(duration=0.3, controllers=["stand_in"])
        params.hand.controller = "stand_in"
        diagram, handles = build_arm_hand_diagram(params)
        return simulate_arm_hand(diagram, handles, params.duration)

    fast = run()
    monkeypatch.setattr(
        ObjectPDStandIn,
        "_control_torques",
        lambda self, q, x_o, u: control_torques(q, x_o, u, self._squeeze, self._geometry),
    )
    reference = run()
    assert fast.failure is None and reference.failure is None
    for name in ("t", "q_arm", "v_arm", "q_hand", "x_o", "contact"):
        np.testing.assert_allclose(
            getattr(fast, name), getattr(reference, name), rtol=0.0, atol=1e-9, err_msg=name
        )
