"""The closed-loop contact simulation: builds, simulates, tracks the paper's move at IC1 with no
static error and with the contact forces inside the cones, carries the object from IC2 with the
paper's C^Delta at the paper's D-region; gain files are checked."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from robust_dexterity.models.hand import ContactMaterial
from robust_dexterity.sims.hand.closed_loop import (
    ClosedLoopConfig,
    build_closed_loop,
    run_closed_loop,
)
from robust_dexterity.sims.hand.gains import controller_params, load_gain_file, nominal_gain


@pytest.fixture(scope="module")
def ic1_run():
    config = ClosedLoopConfig(ic=1, delta=0.0, duration=8.0)
    return run_closed_loop(config, controller_params(nominal_gain()))


def test_diagram_has_the_named_parts():
    diagram, handles = build_closed_loop(ClosedLoopConfig(), controller_params(nominal_gain()))
    names = {system.get_name() for system in diagram.GetSystems()}
    assert {"controller", "reference", "contact_monitor", "hand_state", "actuation"} <= names
    assert handles.plant.time_step() == pytest.approx(1e-3)
    assert handles.plant.get_discrete_contact_solver().name == "kSap"


def test_ic1_reaches_the_reference_without_static_error_inside_the_cones(ic1_run):
    m = ic1_run.metrics
    assert m["completed"] and m["grasp_kept"]
    assert m["simulated_time_s"] == pytest.approx(8.0, abs=2e-3)
    # The reference moved 40 mm and 11 deg; the object ends on it.
    final_reference = ic1_run.reference[-1, :3]
    np.testing.assert_allclose(
        final_reference - ic1_run.reference[0, :3], [0.040, 0.0, -math.radians(11)], atol=1e-9
    )
    assert m["final_position_error_mm"] < 0.2
    assert m["final_angle_error_deg"] < 0.2
    # Contact forces inside the friction cones all the time, both contacts loaded, no slip.
    assert m["max_cone_ratio"] < 1.0
    assert m["max_cone_violation_N"] == 0.0
    assert m["min_normal_force_N"] > 0.05
    assert max(m["slip_mm"]) < 0.5


def test_rolling_estimate_follows_the_true_object(ic1_run):
    error = ic1_run.estimate[:, :3] - ic1_run.object_pose
    assert np.abs(error[:, :2]).max() < 1e-4  # m
    assert np.abs(error[:, 2]).max() < math.radians(0.2)


def test_contact_2_shift_is_physical():
    """With delta != 0 the fingers start on the true object: q0 = IK(x_o0, delta) != q_eq."""
    config = ClosedLoopConfig(ic=1, delta=0.004)
    from robust_dexterity.models.hand import Q_EQ

    assert np.abs(config.q0 - Q_EQ).max() > 1e-3
    np.testing.assert_allclose(ClosedLoopConfig(ic=1).q0, Q_EQ, atol=2e-4)


def test_bad_configurations_are_refused():
    with pytest.raises(ValueError, match="ic=3"):
        ClosedLoopConfig(ic=3)
    with pytest.raises(ValueError, match="outside Delta"):
        ClosedLoopConfig(delta=0.01)
    with pytest.raises(ValueError, match="duration"):
        ClosedLoopConfig(duration=-1.0)


def test_gain_file_for_another_model_is_refused(tmp_path):
    from robust_dexterity.sims.hand.gains import gains_path, save_gains
    from robust_dexterity.synthesis.controllers import ControllerGains

    gains = ControllerGains(
        "opt",
        nominal_gain(),
        np.eye(6),
        np.zeros((3, 6)),
        -1.0,
        metadata={"spec_hash": "0123456789abcdef", "model_fingerprint": "another-hand"},
    )
    save_gains(gains, tmp_path)
    with pytest.raises(ValueError, match="made for spec 0123456789abcdef"):
        load_gain_file(gains_path(tmp_path, "opt"), "opt")
    path = tmp_path / "broken.json"
    payload = json.loads(gains_path(tmp_path, "opt").read_text())
    payload["gain"] = np.zeros((3, 5)).tolist()
    path.write_text(json.dumps(payload))
    with pytest.raises(ValueError, match=r"expected \(3, 6\)"):
        load_gain_file(path, "opt")


def test_cli_sim_prints_metrics_and_saves_a_replay(tmp_path, capsys):
    from robust_dexterity.sims.cli import main

    argv = ["hand", "sim", "--controller", "nominal", "--duration", "0.3", "--out", str(tmp_path)]
    assert main([*argv, "--json", "--meshcat", "--no-hold"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["metrics"]["completed"] is True
    assert payload["metrics"]["grasp_kept"] is True
    replay = tmp_path / "hand" / "sim_ic1_nominal_delta0mm.html"
    assert replay.exists() and replay.stat().st_size > 10_000
    assert (tmp_path / "hand" / "sim_ic1_nominal_delta0mm_tracking.png").exists()


@pytest.mark.slow
def test_figures_are_written_with_metrics_per_controller_and_ic(tmp_path):
    from robust_dexterity.sims.hand.figures import run_figures

    summary = run_figures(tmp_path, duration=3.0, controllers=("nominal",), progress=False)
    for key in ("fig2", "fig3", "fig4", "fig5", "fig6"):
        path = summary.figures[key]
        assert path.exists() and path.stat().st_size > 10_000
    entry = summary.metrics["nominal"]
    assert entry.ic1["grasp_kept"] and entry.ic2["grasp_kept"]
    # The implemented loop is stable along the trajectory (the design model's panel need not be).
    assert entry.ic1_implemented_max_pole_real < 0
    assert entry.ic2_implemented_max_pole_real < 0


def test_cli_figures_with_a_synthesis_region(tmp_path, capsys):
    from robust_dexterity.sims import cli
    from robust_dexterity.sims.cli import main
    from robust_dexterity.sims.command import prepare

    flags = ["hand", "figures", "--r", "300", "--mu", "2", "--out", str(tmp_path)]
    args = cli.build_parser(flags).parse_args(flags)
    prepare(args, "hand figures")  # the flags write into HandFiguresParams before validation
    config = args.params.synthesis.synthesis()
    assert config.region.r == 300 and config.mu == 2 and config.region.alpha == 0.5
    argv = [
        "hand",
        "figures",
        "--controllers",
        "nominal",
        "--duration",
        "0.3",
        "--out",
        str(tmp_path),
    ]
    assert main([*argv, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary["figures"]) == {"fig2", "fig3", "fig4", "fig5", "fig6"}
    assert summary["metrics"]["nominal"]["ic2"]["grasp_kept"] is True


def test_paper_c_delta_at_the_paper_region_carries_the_object_at_ic2(tmp_path):
    """C^Delta synthesized at the paper's D-region (r = 7; feasible with the calibrated hand of
    docs/hand.md) moves the object from IC2 along the paper's move inside the friction cones."""
    from robust_dexterity.sims.hand.closed_loop import reference_trajectory
    from robust_dexterity.sims.hand.gains import controller_gain

    gain, info = controller_gain("delta", tmp_path)
    assert info["gamma"] < -1e-3  # a clear margin, not a 1e-6 borderline solution
    config = ClosedLoopConfig(ic=2, duration=5.0)  # the move ends at 2.5 s
    run = run_closed_loop(config, controller_params(gain))
    metrics = run.metrics
    assert metrics["completed"] and metrics["grasp_kept"] and metrics["failure"] is None
    assert metrics["max_cone_violation_N"] == 0.0 and metrics["max_cone_ratio"] < 0.7
    target = reference_trajectory(config).value(config.duration).ravel()[:3]
    start = run.object_pose[0]
    assert target[0] - start[0] == pytest.approx(0.04)
    # The object travels the 40 mm and ends within 1 mm / 0.5 deg of the target (static error at
    # 6 s: 0.3 mm / 0.04 deg, docs/closed_loop.md).
    assert run.object_pose[-1, 0] - start[0] > 0.035
    assert np.abs(run.object_pose[-1, :2] - target[:2]).max() < 1e-3
    assert abs(run.object_pose[-1, 2] - target[2]) < math.radians(0.5)


def test_fast_controller_tick_gives_the_reference_trajectories():
    # The same physics and law: the closed loop with the controller's fast per-tick path and with
    # the reference control_law evaluated the slow way, step for step (0.4 s of the move at IC1,
    # with a contact offset so the rolling estimate and the cone QP are exercised).
    config = ClosedLoopConfig(ic=1, delta=0.002, duration=0.4, move_start=0.05)
    params = controller_params(nominal_gain())
    fast = run_closed_loop(config, params)
    slow = run_closed_loop(config, params, reference_law=True)
    assert fast.times.size == slow.times.size > 350
    for name in ("object_pose", "object_velocity", "joint_angles", "estimate", "torque"):
        np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), rtol=0, atol=1e-9)
    assert np.abs(fast.object_pose[-1] - fast.object_pose[0]).max() > 1e-4  # it did move


def test_closed_loop_runs_on_drakes_configs_and_the_models_contact_material():
    """ClosedLoopConfig nests Drake's MultibodyPlantConfig / SimulatorConfig and the model's
    ContactMaterial; the diagram's plant and geometries carry exactly what they say."""
    config = ClosedLoopConfig(
        plant=MultibodyPlantConfig(
            time_step=2e-3, discrete_contact_approximation="sap", contact_model="point"
        ),
        contact=ContactMaterial(point_contact_stiffness=2.5e4, relaxation_time=0.02),
    )
    default = ClosedLoopConfig()
    assert (default.plant.time_step, default.plant.discrete_contact_approximation) == (1e-3, "sap")
    assert default.plant.contact_model == "point"
    assert default.contact == ContactMaterial(point_contact_stiffness=1e4, relaxation_time=0.05)
    _, handles = build_closed_loop(config, controller_params(nominal_gain()))
    assert handles.plant.time_step() == 2e-3
    inspector = handles.scene_graph.model_inspector()
    ids = inspector.GetAllGeometryIds(Role.kProximity)
    assert len(ids) == 3
    for geometry_id in ids:
        props = inspector.GetProximityProperties(geometry_id)
        assert props.GetProperty("material", "point_contact_stiffness") == 2.5e4
        assert props.GetProperty("material", "relaxation_time") == 0.02
    with pytest.raises(ValueError, match=r"plant\.time_step = 0\.0"):
        ClosedLoopConfig(plant=MultibodyPlantConfig(time_step=0.0))


def test_trajectory_does_not_depend_on_the_integrator():
    """The loop has no continuous state (docs/closed_loop.md): a short run with another
    SimulatorConfig integrator gives the same trajectory, bit for bit."""
    base = ClosedLoopConfig(ic=1, duration=0.1)
    other = ClosedLoopConfig(
        ic=1,
        duration=0.1,
        simulator=SimulatorConfig(integration_scheme="runge_kutta2", max_step_size=1e-3),
    )
    params = controller_params(nominal_gain())
    a, b = run_closed_loop(base, params), run_closed_loop(other, params)
    np.testing.assert_array_equal(a.object_pose, b.object_pose)
    np.testing.assert_array_equal(a.torque, b.torque)


def test_figures_workers_must_be_a_count(capsys):
    """``rdex hand figures --workers 0`` and the demo's kernel stage ``workers: 0`` are errors
    naming the value, before any run."""
    from robust_dexterity.sims.cli import main
    from robust_dexterity.sims.kernels.params import KernelParams

    assert main(["hand", "figures", "--workers", "0"]) == 2
    assert "--workers 0: workers = 0 must be an integer >= 1" in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"workers = 1\.5 must be an integer >= 1"):
        KernelParams(workers=1.5)
