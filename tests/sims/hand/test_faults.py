"""Faults in the hand loop: each fault really changes the loop (real Drake diagrams, short runs)."""

import numpy as np
import pytest
from robust_dexterity.sims.hand.closed_loop import ClosedLoopConfig
from robust_dexterity.sims.hand.faults import (
    LoopFault,
    campaign_tasks,
    clopper_pearson,
    run_fault_task,
    run_faulty,
    summarize,
)
from robust_dexterity.sims.hand.gains import nominal_gain
from robust_dexterity.sims.hand.results import CampaignLevels, FaultRun, FaultsResult, FirstFailure

GAIN = nominal_gain()
SHORT = ClosedLoopConfig(ic=1, duration=0.08)


@pytest.fixture(scope="module")
def clean():
    return run_faulty(SHORT, GAIN, LoopFault())


def test_encoder_noise_shows_in_the_controllers_input_only(clean):
    noisy = run_faulty(SHORT, GAIN, LoopFault("noise", 1e-3, seed=4))
    error = noisy.sensed_state[:, :4] - noisy.joint_angles
    assert 0.7e-3 < error.std() < 1.3e-3  # the encoders read q + N(0, 1 mrad)
    assert not np.allclose(noisy.torque, clean.torque, atol=1e-6)  # and the controller reacts
    again = run_faulty(SHORT, GAIN, LoopFault("noise", 1e-3, seed=4))
    np.testing.assert_array_equal(again.sensed_state, noisy.sensed_state)  # reproducible


@pytest.mark.parametrize("ticks", [1, 3])
def test_delay_shifts_the_command_by_whole_ticks(ticks):
    r = run_faulty(SHORT, GAIN, LoopFault("delay", ticks))
    np.testing.assert_array_equal(r.applied_torque[ticks:], r.torque[:-ticks])  # 1 ms log = tick
    assert not np.allclose(r.applied_torque[ticks - 1 :], r.torque[: len(r.torque) - ticks + 1])


def test_saturation_caps_the_torque(clean):
    limit = 0.5 * np.abs(clean.torque).max()
    r = run_faulty(SHORT, GAIN, LoopFault("saturation", limit))
    assert np.abs(r.applied_torque).max() == pytest.approx(limit)
    assert np.abs(r.torque).max() > limit  # the controller asks for more than it gets
    np.testing.assert_array_equal(r.applied_torque, np.clip(r.torque, -limit, limit))


def test_friction_and_contact_faults_change_the_true_plant_only():
    low = LoopFault("friction", 0.25).config(SHORT)
    assert low.geometry.friction == pytest.approx(0.25 * SHORT.geometry.friction)
    edge = LoopFault("contact", -0.004).config(SHORT)
    assert edge.delta == -0.004 and not np.allclose(edge.q0, SHORT.q0)  # grasped elsewhere
    with pytest.raises(ValueError, match="delta"):
        LoopFault("contact", 0.006).config(SHORT)
    with pytest.raises(ValueError, match="fault = 'wind'; valid: noise"):
        LoopFault("wind", 1.0)
    with pytest.raises(ValueError, match="whole number of ticks"):
        LoopFault("delay", 1.5)


def test_a_small_campaign_gives_rates_with_intervals():
    tasks = campaign_tasks(2, seed=0, duration=0.3, gain=GAIN, saturation=0.02)
    assert [t[0].kind for t in tasks][::2] == [
        "none",
        "noise",
        "delay",
        "saturation",
        "friction",
        "contact",
    ]
    assert {t[0].level for t in tasks if t[0].kind == "contact"} == {-0.004, 0.005}
    rows = [run_fault_task(t) for t in tasks if t[0].kind in ("none", "saturation")]
    summary = summarize(rows)
    assert summary["none"].runs == 2
    lo, hi = summary["none"].success_interval
    assert 0.0 <= lo <= summary["none"].success_rate <= hi <= 1.0
    assert clopper_pearson(0, 10)[0] == 0.0 and clopper_pearson(10, 10)[1] == 1.0
    assert clopper_pearson(100, 200) == pytest.approx((0.4286, 0.5714), abs=1e-3)


def test_report_section_lists_every_fault():
    from robust_dexterity.sims.hand.faults import report_section

    rows = [FaultRun(kind, 0.0, 0, True, None, True, True, 1.0, 0.1) for kind in ("none", "noise")]
    levels = CampaignLevels(2e-3, 1, 0.01, 0.5, [-0.004, 0.005])
    result = FaultsResult(1, 0, 1.0, 0.02, 7, levels, 0.95, "serial", 1, summary=summarize(rows))
    result.first_failure = [FirstFailure("delay", 7.0, 6.0, 8, "")]
    section = report_section(result)
    assert [r[0] for r in section.tables[0].rows] == ["none", "noise"]
    assert section.tables[1].rows == [["delay", "7 ticks", "6 ticks", "8"]]


def test_bisection_brackets_the_first_failure_of_saturation():
    """Zero torque lets the grasp go (no squeeze), the full peak keeps it: the bisection returns a
    bracket inside (0, peak) whose ends are a success and a failure."""
    from robust_dexterity.sims.hand.faults import _bisect_task, nominal_peak_torque

    peak = nominal_peak_torque(GAIN, 0.3)
    found = _bisect_task(("saturation", GAIN, 0.3, peak, 3))
    assert found.fault == "saturation" and found.evaluations == 5
    assert 0.0 <= found.first_failure < found.last_success <= peak
    assert found.last_success - found.first_failure == pytest.approx(peak / 8)
