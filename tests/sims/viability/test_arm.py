"""Baxter under the viability filters: the thesis' joint-space and Cartesian tests (Sec. 2.4.2)."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from robust_dexterity.models import baxter
from robust_dexterity.sims.viability import arm, arm_study
from robust_dexterity.synthesis.viability import (
    VIOLATION_TOLERANCE,
    JointLimits,
    step_double_integrator,
)
from robust_dexterity.systems.acceleration_plant import (
    IdealAccelerationPlant,
    InverseDynamicsTorque,
)


def _ideal_joint(method, kind, duration=2.0):
    params = arm.ArmJointParams(duration=duration, disturbance=arm.DisturbanceParams(kind=kind))
    diagram, handles = arm.build_arm_joint_diagram(params, method, "ideal")
    return arm_study.violation_metrics(arm.simulate(diagram, handles, params.duration))


@pytest.mark.parametrize("kind", ["max", "sign"])
def test_joint_space_robust_has_no_violation_and_naive_violates(kind):
    robust = _ideal_joint("robust", kind)
    assert robust["steps_in_violation"] == 0
    assert robust["max_position_violation"] <= VIOLATION_TOLERANCE
    assert robust["max_velocity_violation"] <= VIOLATION_TOLERANCE
    naive = _ideal_joint("naive", kind)
    # Joint 0 (left_s0) is driven past its upper limit.
    assert naive["steps_in_violation"] > 0
    assert naive["worst_joint"] == "left_s0"
    assert naive["max_position_violation"] > 0.01 or naive["max_velocity_violation"] > 0.01


def test_joint_space_target_and_capped_disturbance():
    params = arm.ArmJointParams(duration=0.5)
    _, handles = arm.build_arm_joint_diagram(params, "robust", "ideal")
    limits = JointLimits.from_limits(baxter.baxter_arm_limits())
    # At dt = 0.05 s the elbows (v_max = 1.5, a_max = 30) admit no disturbance at all.
    assert handles.capped_joints == ["left_e0", "left_e1", "right_e0", "right_e1"]
    capped = [baxter.ARM_JOINT_NAMES.index(n) for n in handles.capped_joints]
    np.testing.assert_array_equal(handles.w_max[capped], 0.0)
    others = np.setdiff1d(np.arange(14), capped)
    np.testing.assert_allclose(handles.w_max[others], limits.a_max[others] / 3.0)
    # Without the cap the robust filter refuses the scenario rather than weakening its claim.
    strict = arm.ArmJointParams(disturbance=arm.DisturbanceParams(cap_to_admissible=False))
    with pytest.raises(ValueError, match="discrete-time condition"):
        arm.build_arm_joint_diagram(strict, "robust", "ideal")


@pytest.mark.parametrize("kind", ["max", "sign"])
def test_cartesian_robust_has_no_violation_and_naive_violates(kind):
    params = arm.ArmCartesianParams(duration=1.5, disturbance=arm.DisturbanceParams(kind=kind))
    metrics = {}
    for method in ("robust", "naive"):
        diagram, handles = arm.build_arm_cartesian_diagram(params, method, "ideal")
        metrics[method] = arm_study.violation_metrics(
            arm.simulate(diagram, handles, params.duration)
        )
    assert metrics["robust"]["steps_in_violation"] == 0
    assert metrics["naive"]["steps_in_violation"] > 0


_finite = st.floats(-20.0, 20.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    q=st.lists(_finite, min_size=2, max_size=2),
    v=st.lists(_finite, min_size=2, max_size=2),
    a=st.lists(_finite, min_size=2, max_size=2),
    w=st.lists(_finite, min_size=2, max_size=2),
    dt=st.sampled_from([0.01, 0.05, 0.1]),
)
def test_ideal_plant_is_the_exact_discrete_double_integrator(q, v, a, w, dt):
    # Constant acceleration and disturbance over one control period, one RK2 step of it.
    plant = IdealAccelerationPlant(2, q0=q, v0=v)
    simulator = Simulator(plant)
    context = simulator.get_mutable_context()
    plant.GetInputPort("acceleration").FixValue(context, a)
    plant.GetInputPort("disturbance").FixValue(context, w)
    ResetIntegratorFromFlags(simulator, "runge_kutta2", dt)
    simulator.AdvanceTo(dt)
    x = plant.GetOutputPort("state").Eval(context)
    q1, v1 = step_double_integrator(q, v, np.add(a, w), dt)
    np.testing.assert_allclose(x, np.concatenate([q1, v1]), rtol=1e-12, atol=1e-12)


@pytest.fixture(scope="module")
def torque_diagram():
    plant = MultibodyPlant(time_step=0.0)
    baxter.add_baxter(plant)
    builder = DiagramBuilder()
    builder.AddSystem(plant)
    torque = builder.AddSystem(InverseDynamicsTorque(plant, 0.01))
    builder.ExportInput(torque.GetInputPort("acceleration"), "acceleration")
    builder.ExportInput(torque.GetInputPort("disturbance"), "disturbance")
    builder.Connect(plant.get_state_output_port(), torque.GetInputPort("state"))
    builder.Connect(torque.GetOutputPort("actuation"), plant.get_actuation_input_port())
    return builder.Build(), plant


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_inverse_dynamics_torque_realizes_the_acceleration_at_the_sample(torque_diagram, seed):
    diagram, plant = torque_diagram
    rng = np.random.default_rng(seed)
    limits = baxter.urdf_arm_joint_limits()
    context = diagram.CreateDefaultContext()
    a, w = rng.uniform(-30, 30, 14), rng.uniform(-10, 10, 14)
    diagram.GetInputPort("acceleration").FixValue(context, a)
    diagram.GetInputPort("disturbance").FixValue(context, w)
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, rng.uniform(limits.q_min, limits.q_max))
    plant.SetVelocities(plant_context, rng.uniform(-limits.v_max, limits.v_max))
    diagram.ExecuteInitializationEvents(context)  # samples M(q) and C v - g + D v
    vdot = plant.get_generalized_acceleration_output_port().Eval(plant_context)
    np.testing.assert_allclose(vdot, a + w, rtol=1e-9, atol=1e-8)


def test_multibody_run_simulates_and_reports_the_gap():
    params = arm.ArmJointParams(duration=0.3)
    result = arm_study.run_arm_joint(
        params, methods=["robust"], plants=["multibody"], out_dir=_tmp(), progress=False
    )
    entry = result.plants["multibody"]
    row = entry.table["robust"]
    assert row.steps == 6
    assert np.isfinite(row.max_position_violation) and row.max_position_violation >= 0
    gap = entry.acceleration_gap["robust"]
    assert np.isfinite(gap.max_per_step) and gap.max_per_step > 0
    assert set(gap.covering_ratio) == set(baxter.ARM_JOINT_NAMES)
    _check_json_as_before(result)


def _check_json_as_before(result):
    """to_jsonable(ArmStudyResult) is the dict _run_scenario built before its result was typed:
    the same keys in the same order, the optional entries absent when not run."""
    from robust_dexterity.sims.common import to_jsonable

    payload = to_jsonable(result)
    assert list(payload) == [
        "scenario", "disturbance", "name", "params", "plants", "w_max", "injected_w_max",
        "w_max_capped_joints", "figures",
    ]  # fmt: skip
    for plant, entry in result.plants.items():
        keys = ["table", "realtime_factor"]
        keys += ["acceleration_gap"] * (plant == "multibody")
        keys += ["replays"] * (entry.replays is not None)
        keys += ["plotted_joint"] * (result.scenario == "arm_cartesian")
        assert list(payload["plants"][plant]) == keys
        for method, row in entry.table.items():
            # The row of before: the five entries of _table_row, in its order.
            assert payload["plants"][plant]["table"][method] == {
                "max_position_violation": row.max_position_violation,
                "max_velocity_violation": row.max_velocity_violation,
                "steps_in_violation": row.steps_in_violation,
                "steps": row.steps,
                "worst_joint": row.worst_joint,
            }
        for gap in payload["plants"][plant].get("acceleration_gap", {}).values():
            assert list(gap) == [
                "max_instantaneous", "max_per_step", "max_per_step_joint",
                "max_per_step_over_a_max", "worst_joint", "per_step", "covering_ratio",
                "covered_by_admissible_w_max",
            ]  # fmt: skip
    assert payload["params"]["q0"] == "middle of every joint's range"


def test_cartesian_result_json_as_before():
    params = arm.ArmCartesianParams(duration=0.05)
    result = arm_study.run_arm_cartesian(
        params, methods=["naive"], plants=["ideal"], out_dir=_tmp(), progress=False
    )
    assert result.plants["ideal"].plotted_joint in baxter.ARM_JOINT_NAMES
    _check_json_as_before(result)


def _tmp():
    import tempfile
    from pathlib import Path

    return Path(tempfile.mkdtemp(prefix="arm_"))


def test_cli_json_run(tmp_path, capsys):
    from robust_dexterity.sims.cli import main

    code = main(
        [
            "viability",
            "arm-joint",
            "--method",
            "robust",
            "--plant",
            "ideal",
            "--disturbance",
            "max",
            "--duration",
            "0.5",
            "--no-progress",
            "--out",
            str(tmp_path),
            "--json",
        ]
    )
    assert code == 0
    payload = json.loads(capsys.readouterr().out)
    row = payload["plants"]["ideal"]["table"]["robust"]
    assert row["steps_in_violation"] == 0 and row["steps"] == 10
    folder = tmp_path / "viability_arm"
    assert (folder / "arm_joint_max_ideal_time.png").stat().st_size > 0
    assert json.loads((folder / "arm_joint_max.json").read_text())["scenario"] == "arm_joint"


def test_bad_choices_are_clear_errors():
    with pytest.raises(ValueError, match="disturbance"):
        arm.DisturbanceParams(kind="gaussian")
    with pytest.raises(ValueError, match=r"disturbance seed = -1 must be an integer >= 0"):
        arm.DisturbanceParams(kind="random", seed=-1)
    with pytest.raises(ValueError, match="plant"):
        arm_study.run_arm_joint(arm.ArmJointParams(duration=0.1), ["robust"], ["rigid"], _tmp())
    with pytest.raises(ValueError, match="side"):
        arm.ArmCartesianParams(side="middle")


@pytest.mark.slow
def test_cli_meshcat_replay(tmp_path):
    from robust_dexterity.sims.cli import main

    code = main(
        [
            "viability",
            "arm-joint",
            "--method",
            "robust",
            "--plant",
            "multibody",
            "--duration",
            "0.2",
            "--meshcat",
            "--no-hold",
            "--no-progress",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    replay = tmp_path / "viability_arm" / "arm_joint_sign_robust_replay.html"
    text = replay.read_text()
    assert "<html" in text.lower() and "animation" in text.lower()
