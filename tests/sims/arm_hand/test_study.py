"""Baxter carrying the hand: the diagram builds, simulates, keeps the arm's joint bounds and the
grasp (sims/arm_hand/)."""

import numpy as np
import pytest
from pydrake.multibody.tree import MultibodyForces
from robust_dexterity.models import baxter
from robust_dexterity.models.hand import Q_EQ, XO_EQ
from robust_dexterity.sims.arm_hand.diagram import build_arm_hand_diagram, simulate_arm_hand
from robust_dexterity.sims.arm_hand.params import ArmHandParams
from robust_dexterity.sims.arm_hand.study import (
    ArmHandResult,
    FixedBaseCost,
    RunSummary,
    arm_metrics,
    hand_metrics,
    palm_acceleration,
)
from robust_dexterity.sims.common import to_jsonable
from robust_dexterity.synthesis.hand_dynamics import control_torques


@pytest.fixture(scope="module")
def moving_run():
    params = ArmHandParams(duration=1.2)
    params.hand.controller = "stand_in"
    diagram, handles = build_arm_hand_diagram(params)
    return simulate_arm_hand(diagram, handles, params.duration)


def test_scenario_controller_holds_the_object_with_the_arm_still():
    """The paper's state feedback (issue 6's ObjectStateFeedback, nominal gain inside the D-region)
    on the mounted hand, plus MountedHandCompensation."""
    params = ArmHandParams(duration=1.0)
    params.hand.controller = "scenario"
    params.hand.gain = "nominal"
    diagram, handles = build_arm_hand_diagram(params, arm_still=True)
    run = simulate_arm_hand(diagram, handles, params.duration)
    assert run.failure is None
    metrics = hand_metrics(run)
    assert metrics.both_contacts_fraction == 1.0
    assert metrics.max_cone_ratio < 1.0
    assert metrics.max_position_error_mm < 5.0
    assert arm_metrics(run).max_position_violation == 0.0


def _scenario_run(base_compensation: str, duration: float = 1.5):
    params = ArmHandParams(duration=duration)
    params.hand.controller = "scenario"
    params.hand.gain = "nominal"
    params.hand.base_compensation = base_compensation
    diagram, handles = build_arm_hand_diagram(params)
    return simulate_arm_hand(diagram, handles, params.duration)


def test_scenario_controller_keeps_the_grasp_with_the_arm_moving():
    """With the wrist's acceleration fed forward (MountedHandCompensation), the paper's state
    feedback keeps both contacts, the cones and the object on its reference while the arm runs
    its disturbed path, and the arm keeps its bounds."""
    run = _scenario_run("commanded")
    assert run.failure is None
    metrics = hand_metrics(run)
    assert metrics.both_contacts_fraction == 1.0
    assert metrics.max_cone_ratio < 0.9  # never at the cone's edge: no sliding
    assert metrics.sliding_fraction == 0.0
    assert metrics.max_position_error_mm < 2.0
    assert abs(metrics.final_rotation_error_deg) < 1.0
    assert metrics.max_normal_force > 1.0  # the squeeze rose against the base's load
    arm = arm_metrics(run)
    assert arm.max_position_violation == 0.0 and arm.max_velocity_violation <= 1e-9
    assert palm_acceleration(run).max_in_plane_acceleration > 5.0  # the base really moves


def test_without_the_base_feedforward_the_scenario_controller_loses_the_object():
    """The fixed-base design (gravity and velocity terms only) on the same disturbed path."""
    metrics = hand_metrics(_scenario_run("none"))
    assert not metrics.grasp_kept
    assert metrics.sliding_fraction > 0.01
    assert metrics.max_position_error_mm > 20.0


def test_compensation_is_the_inverse_dynamics_at_the_estimated_object_pose():
    """Object rows: with the arm at rest, the wrench the contacts must add to give the object the
    palm's acceleration, m a_object (hand frame, from Drake's kinematics, not its inverse
    dynamics), minus gravity; finger rows: inverse dynamics of the fingers. The object's pose is
    the estimate's, not the plant's."""
    from robust_dexterity.systems.mounted_hand import MountedHandCompensation

    params = ArmHandParams(duration=0.1)
    params.hand.controller = "scenario"
    params.hand.gain = "nominal"
    _, handles = build_arm_hand_diagram(params)
    plant, hand = handles.plant, handles.hand
    arm_v = handles.baxter.velocity_indices
    compensation = MountedHandCompensation(plant, hand, arm_v)
    rng = np.random.default_rng(7)
    context = plant.CreateDefaultContext()
    object_q = hand.object_joint.position_start() + np.arange(3)
    for _ in range(5):
        a_arm = rng.uniform(-3.0, 3.0, arm_v.size)
        estimate = np.concatenate([XO_EQ + rng.uniform(-0.003, 0.003, 3), np.zeros(3)])
        x = plant.GetPositionsAndVelocities(context).copy()
        x[object_q] = estimate[:3] + 0.01  # the plant's own object pose must not be used
        tau = compensation.generalized_forces(x, estimate, a_arm)

        x[object_q] = estimate[:3]
        plant.SetPositionsAndVelocities(context, x)
        vdot = np.zeros(plant.num_velocities())
        vdot[arm_v] = a_arm
        body = hand.object_body
        accelerations = plant.CalcSpatialAccelerationsFromVdot(context, vdot)
        a_WB = accelerations[body.index()]
        X_WB = body.EvalPoseInWorld(context)
        p_BoBcm_W = X_WB.rotation() @ body.CalcCenterOfMassInBodyFrame(context)
        a_WBcm = a_WB.Shift(p_BoBcm_W, np.zeros(3)).translational()  # at rest: omega = 0
        R_WH = handles.palm.CalcPoseInWorld(context).rotation()
        mass = body.get_mass(context)
        gravity = plant.gravity_field().gravity_vector()
        expected_force = R_WH.inverse() @ (mass * (a_WBcm - gravity))
        np.testing.assert_allclose(
            tau[hand.object_joint.velocity_start() + np.arange(2)],
            expected_force[:2],
            rtol=1e-9,
            atol=1e-9,
        )
        forces = MultibodyForces(plant)
        plant.CalcForceElementsContribution(context, forces)
        finger_v = [j.velocity_start() for j in hand.finger_joints]
        reference = plant.CalcInverseDynamics(context, vdot, forces)
        np.testing.assert_allclose(tau[finger_v], reference[finger_v], rtol=1e-12, atol=1e-12)
        assert np.abs(tau[finger_v]).max() > 0.01  # the fingers' own inertial load is not small


def test_one_plant_holds_arm_hand_and_object(moving_run):
    plant = moving_run.handles.plant
    assert plant.time_step() == pytest.approx(1e-3)
    # 14 arm joints, 4 finger joints, the object's planar joint (x, y, theta).
    assert plant.num_velocities() == baxter.NUM_ARM_JOINTS + 4 + 3
    assert plant.num_actuated_dofs() == baxter.NUM_ARM_JOINTS + 4
    names = {plant.GetModelInstanceName(i) for i in moving_run.handles.hand.finger_instances}
    assert names == {"finger_1", "finger_2"}


def test_arm_moves_and_keeps_its_joint_bounds(moving_run):
    metrics = arm_metrics(moving_run)
    assert metrics.max_position_violation == 0.0
    assert metrics.max_velocity_violation <= 1e-9
    # The arm really moves (the wrist path and the adversarial disturbance).
    travelled = np.abs(moving_run.q_arm[:, -1] - moving_run.q_arm[:, 0]).max()
    assert travelled > 0.05


def test_hand_keeps_the_grasp_and_the_cones(moving_run):
    metrics = hand_metrics(moving_run)
    assert metrics.both_contacts_fraction == 1.0
    assert metrics.max_cone_ratio < 1.0
    assert metrics.max_position_error_mm < 5.0
    # The object moved along the reference (the move starts at 0.5 s).
    assert moving_run.x_o[0, -1] - XO_EQ[0] > 0.005


def test_stand_in_torques_are_eq3_plus_gravity_compensation(moving_run):
    controller = moving_run.handles.hand_controller
    plant = moving_run.handles.plant
    context = plant.CreateDefaultContext()
    x = plant.GetPositionsAndVelocities(context)
    reference = np.concatenate([XO_EQ + np.array([0.001, 0.0, 0.0]), np.zeros(3)])
    tau, error = controller.torques(x, reference)
    np.testing.assert_allclose(error, [0.001, 0.0, 0.0], atol=1e-12)
    gravity = plant.CalcGravityGeneralizedForces(context)
    hand = moving_run.handles.hand
    finger_v = [j.velocity_start() for j in hand.finger_joints]
    object_v = hand.object_joint.velocity_start() + np.arange(3)
    u = controller._M @ (controller._kp * error) - gravity[object_v]
    expected = control_torques(Q_EQ, XO_EQ, u, controller._squeeze) - gravity[finger_v]
    np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-12)


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match=r"hand\.squeeze"):
        ArmHandParams().hand.__class__(squeeze=-1.0)
    with pytest.raises(ValueError, match=r"arm\.amplitude"):
        ArmHandParams().arm.__class__(amplitude=[0.1, 0.2])
    with pytest.raises(ValueError, match="telepathy"):
        ArmHandParams(controllers=["telepathy"])
    with pytest.raises(ValueError, match=r"hand\.base_compensation = 'measured'"):
        ArmHandParams().hand.__class__(base_compensation="measured")
    with pytest.raises(ValueError, match=r"hand\.scenario_control_offset = 0\.002 s"):
        ArmHandParams().hand.__class__(scenario_control_offset=2e-3)


def test_random_disturbance_follows_its_seed():
    """arm.disturbance.seed reaches the arm's disturbance source (it was once fixed at 0)."""
    from robust_dexterity.sims.viability.plant import DisturbanceParams

    final = []
    for seed in (0, 0, 1):
        params = ArmHandParams(duration=0.1, controllers=["stand_in"])
        params.hand.controller = "stand_in"
        params.arm.disturbance = DisturbanceParams(kind="random", seed=seed, injected_fraction=0.7)
        diagram, handles = build_arm_hand_diagram(params)
        final.append(simulate_arm_hand(diagram, handles, params.duration).q_arm[:, -1])
    np.testing.assert_array_equal(final[0], final[1])
    assert np.abs(final[0] - final[2]).max() > 1e-6


def test_hand_plane_starts_level(moving_run):
    """Gravity is normal to the hand plane at the start (A.3): the palm's z axis points up."""
    plant = moving_run.handles.plant
    context = plant.CreateDefaultContext()
    R_WH = moving_run.handles.palm.CalcPoseInWorld(context).rotation().matrix()
    np.testing.assert_allclose(R_WH[:, 2], [0.0, 0.0, 1.0], atol=1e-12)


def test_cli_writes_metrics_and_figures(tmp_path, capsys):
    import json

    from robust_dexterity.sims.cli import main

    status = main(
        [
            "arm-hand",
            "--duration",
            "0.3",
            "--no-baseline",
            "--controller",
            "stand_in",
            "--json",
            "--out",
            str(tmp_path),
        ]
    )
    assert status == 0
    payload = json.loads(capsys.readouterr().out)
    assert list(payload["runs"]) == ["stand_in, arm moving"]  # --controller picks the one run
    run = payload["runs"]["stand_in, arm moving"]
    assert run["completed"] and run["arm"]["max_position_violation"] == 0.0
    for figure in payload["figures"]:
        assert (tmp_path / "arm_hand" / figure.split("/")[-1]).stat().st_size > 1000
    assert main(["arm-hand", "--duration", "-1", "--out", str(tmp_path)]) == 2
    argv = ["arm-hand", "--base-compensation", "none", "--controller", "scenario", "--gain"]
    status = main(
        [*argv, "nominal", "--duration", "0.05", "--no-baseline", "--json", "--out", str(tmp_path)]
    )
    assert status == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["params"]["hand"]["base_compensation"] == "none"
    assert payload["params"]["arm"]["disturbance"]["kind"] == "sign"
    argv = ["arm-hand", "--controller", "stand_in", "--disturbance", "random", "--seed", "3"]
    assert (
        main([*argv, "--duration", "0.05", "--no-baseline", "--json", "--out", str(tmp_path)]) == 0
    )
    disturbance = json.loads(capsys.readouterr().out)["params"]["arm"]["disturbance"]
    assert (disturbance["kind"], disturbance["seed"]) == ("random", 3)
    assert list(payload["runs"]) == ["scenario, arm moving"]


def test_typed_result_has_the_json_of_the_old_dict(moving_run):
    """to_jsonable(ArmHandResult) is the dict run_arm_hand built before its result was typed:
    the same keys in the same order, the same values, the optional entries absent while None."""
    import dataclasses

    arm, hand, palm = (f(moving_run) for f in (arm_metrics, hand_metrics, palm_acceleration))
    params = dataclasses.asdict(moving_run.handles.params)
    entry = RunSummary("stand_in", False, True, None, arm, hand, palm, 2.0, 0.5)
    cost = FixedBaseCost(0.1, 0.2, 0.3)
    result = ArmHandResult(params=params, runs={"stand_in, arm moving": entry})
    result.w_max, result.w_max_capped_joints = {"left_s0": 1.0}, ["left_e0"]
    result.fixed_base_cost, result.figures = {"stand_in": cost}, ["a.png"]
    # The dict-building of before (sims/arm_hand/study.py, run_arm_hand), on the same values.
    old_arm = {
        "max_position_violation": arm.max_position_violation,
        "max_velocity_violation": arm.max_velocity_violation,
        "min_position_margin": arm.min_position_margin,
        "max_speed_fraction_of_v_max": arm.max_speed_fraction_of_v_max,
        "joint_closest_to_its_limit": arm.joint_closest_to_its_limit,
    }
    old_hand = {
        k: getattr(hand, k)
        for k in (
            "rms_position_error_mm",
            "max_position_error_mm",
            "final_position_error_mm",
            "rms_rotation_error_deg",
            "final_rotation_error_deg",
            "both_contacts_fraction",
            "max_cone_ratio",
            "sliding_fraction",
            "max_normal_force",
            "grasp_kept",
            "rotation_tracked",
            "simulated_time_s",
        )
    }
    old_palm = {
        "max_in_plane_acceleration": palm.max_in_plane_acceleration,
        "max_inertial_force_over_weight": palm.max_inertial_force_over_weight,
    }
    old = {
        "params": params,
        "runs": {
            "stand_in, arm moving": {
                "controller": "stand_in",
                "arm_still": False,
                "completed": True,
                "failure": None,
                "arm": old_arm,
                "hand": old_hand,
                "palm": old_palm,
                "realtime_factor": 2.0,
                "wall_time_s": 0.5,
            }
        },
        "w_max": {"left_s0": 1.0},
        "w_max_capped_joints": ["left_e0"],
        "fixed_base_cost": {
            "stand_in": {
                "rms_position_error_increase_mm": 0.1,
                "rms_rotation_error_increase_deg": 0.2,
                "max_cone_ratio_increase": 0.3,
            }
        },
        "figures": ["a.png"],
    }
    new = to_jsonable(result)
    assert new == to_jsonable(old)
    assert list(new) == list(old) and list(new["runs"]["stand_in, arm moving"]) == list(
        old["runs"]["stand_in, arm moving"]
    )
    assert list(new["runs"]["stand_in, arm moving"]["hand"]) == list(old_hand)
    # With Meshcat and the scenario controller the optional entries appear, in the old order.
    result.scenario_gain, result.replay = "nominal", "r.html"
    assert list(to_jsonable(result)) == [
        "params",
        "runs",
        "scenario_gain",
        "w_max",
        "w_max_capped_joints",
        "replay",
        "fixed_base_cost",
        "figures",
    ]
