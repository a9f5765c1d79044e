"""Baxter carrying the hand: the diagram builds, simulates, keeps the arm's joint bounds and the
grasp (sims/arm_hand.py)."""

import numpy as np
import pytest

from models import baxter
from models.hand import Q_EQ, XO_EQ
from sims.arm_hand import (
    ArmHandParams,
    arm_metrics,
    build_arm_hand_diagram,
    hand_metrics,
    simulate_arm_hand,
)
from synthesis.hand_dynamics import control_torques


@pytest.fixture(scope="module")
def moving_run():
    params = ArmHandParams(duration=1.2)
    params.hand.controller = "stand_in"
    diagram, handles = build_arm_hand_diagram(params)
    return simulate_arm_hand(diagram, handles, params.duration)


def test_scenario_controller_holds_the_object_with_the_arm_still():
    """The paper's state feedback (issue 6's ObjectStateFeedback, nominal gain inside the D-region)
    on the mounted hand, plus the mounted gravity compensation."""
    params = ArmHandParams(duration=1.0)
    params.hand.controller = "scenario"
    params.hand.gain = "nominal"
    diagram, handles = build_arm_hand_diagram(params, arm_still=True)
    run = simulate_arm_hand(diagram, handles, params.duration)
    assert run.failure is None
    metrics = hand_metrics(run)
    assert metrics["both_contacts_fraction"] == 1.0
    assert metrics["max_cone_ratio"] < 1.0
    assert metrics["max_position_error_mm"] < 5.0
    assert arm_metrics(run)["max_position_violation"] == 0.0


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
    assert metrics["max_position_violation"] == 0.0
    assert metrics["max_velocity_violation"] <= 1e-9
    # The arm really moves (the wrist path and the adversarial disturbance).
    travelled = np.abs(moving_run.q_arm[:, -1] - moving_run.q_arm[:, 0]).max()
    assert travelled > 0.05


def test_hand_keeps_the_grasp_and_the_cones(moving_run):
    metrics = hand_metrics(moving_run)
    assert metrics["both_contacts_fraction"] == 1.0
    assert metrics["max_cone_ratio"] < 1.0
    assert metrics["max_position_error_mm"] < 5.0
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


def test_hand_plane_starts_level(moving_run):
    """Gravity is normal to the hand plane at the start (A.3): the palm's z axis points up."""
    plant = moving_run.handles.plant
    context = plant.CreateDefaultContext()
    R_WH = moving_run.handles.palm.CalcPoseInWorld(context).rotation().matrix()
    np.testing.assert_allclose(R_WH[:, 2], [0.0, 0.0, 1.0], atol=1e-12)


def test_cli_writes_metrics_and_figures(tmp_path, capsys):
    import json

    from sims.cli import main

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
    run = payload["runs"]["stand_in, arm moving"]
    assert run["completed"] and run["arm"]["max_position_violation"] == 0.0
    for figure in payload["figures"]:
        assert (tmp_path / "arm_hand" / figure.split("/")[-1]).stat().st_size > 1000
    assert main(["arm-hand", "--duration", "-1", "--out", str(tmp_path)]) == 2
