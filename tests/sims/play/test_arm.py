"""rdex play arm in process: the naive filter breaks a joint limit where the robust one holds;
the disturbance slider changes the robust filter's bounds; a real browser shows the page."""

import os

import pytest
from pydrake.geometry import Meshcat
from robust_dexterity.sims.play import arm as play

from tests import browser
from tests.sims.play.live import PageCheck, empty_page_screenshot, illustration_count

# The thesis' Cartesian target: outside the workspace, so the QP drives joints into their bounds.
FAR = {play.SLIDER_X: 1.2, play.SLIDER_Y: 0.6, play.SLIDER_Z: 0.4}


@pytest.fixture(scope="module")
def meshcat():
    return Meshcat()


def _reach_far(meshcat):
    def on_poll(t, result):
        if abs(t - 0.1) < 1e-6:
            for name, offset in FAR.items():
                meshcat.SetSliderValue(name, meshcat.GetSliderValue(name) + offset)

    return on_poll


def test_naive_breaks_a_limit_and_robust_holds(meshcat):
    excess = {}
    for method in ("naive", "robust"):
        params = play.PlayArmParams(method=method, duration=3.0, realtime_rate=0.0)
        result = play.run_play_arm(params, meshcat, on_poll=_reach_far(meshcat))
        excess[method] = float(result.max_excess_by_method[method].max())
        states = {s for entry in result.trace for s in entry["joint_states"]}
        if method == "naive":
            assert "past" in states  # a joint was drawn red
        else:
            assert "past" not in states
    assert excess["naive"] > 1e-3, excess
    assert excess["robust"] <= 1e-9, excess


def test_disturbance_slider_changes_the_robust_bounds(meshcat):
    def on_poll(t, result):
        if abs(t - 0.2) < 1e-6:
            meshcat.SetSliderValue(play.SLIDER_LEVEL, 0.3)

    params = play.PlayArmParams(method="robust", level=0.05, duration=0.5, realtime_rate=0.0)
    result = play.run_play_arm(params, meshcat, on_poll=on_poll)
    before = [e for e in result.trace if e["t"] < 0.2 + 1e-9]
    after = [e for e in result.trace if e["t"] > 0.25]
    assert before[0]["level"] == pytest.approx(0.05) and after[-1]["level"] == pytest.approx(0.3)
    # Near a bound the robust filter keeps room for the disturbance: a larger w_max lowers the
    # upper bounds (at the same probe state), on every joint whose bound is active there.
    ub_before, ub_after = before[0]["bounds_at_probe"][1], after[-1]["bounds_at_probe"][1]
    assert (ub_after <= ub_before + 1e-12).all() and (ub_after < ub_before - 1.0).sum() >= 6
    assert any(e["kind"] == "filter" and e["level"] == 0.3 for e in result.events)


def test_method_slider_switches_the_filter(meshcat):
    """The method slider swaps the filter between steps: naive bounds at the probe state are the
    plain acceleration limits' side, the robust ones brake there."""

    def on_poll(t, result):
        if abs(t - 0.2) < 1e-6:
            meshcat.SetSliderValue(play.SLIDER_METHOD, 0)  # naive

    params = play.PlayArmParams(method="robust", duration=0.4, realtime_rate=0.0)
    result = play.run_play_arm(params, meshcat, on_poll=on_poll)
    assert [e["method"] for e in result.events if e["kind"] == "filter"] == ["naive"]
    first, last = result.trace[0], result.trace[-1]
    assert first["method"] == "robust" and last["method"] == "naive"
    # Near the upper bounds, moving toward them: the robust filter asks for braking the naive one
    # does not.
    assert (last["bounds_at_probe"][1] > first["bounds_at_probe"][1] + 1.0).sum() >= 6


@pytest.mark.skipif(
    browser.find_chromium() is None and not os.environ.get("CI"),
    reason="headless Chromium not installed: `apt-get install chromium` (.ci/run does this)",
)
def test_arm_page_in_a_real_browser(meshcat, tmp_path):
    """The live page in headless Chromium: Baxter is drawn and the control panel has every slider;
    sliders moved from Python show in the browser, and the simulation answers (the QP's target
    moves and the arm follows; a higher disturbance level lowers the robust bounds)."""
    robot = play.ROBOTS["baxter"]()
    # record=True: the simplified meshes (what a recorded session streams).
    meshes = illustration_count(lambda plant: robot.add_model(plant, True)) + robot.limits.n_joints
    controls = (play.SLIDER_X, play.SLIDER_Y, play.SLIDER_Z, play.SLIDER_LEVEL, play.SLIDER_METHOD)
    check = PageCheck(meshcat.web_url(), tmp_path / "arm.png", controls, meshes)
    dz, level = 0.25, 0.3  # m up (reachable: the start target is not, in x and y); w_max / a_max
    seen = {}  # trace entries: before the target step, 1.5 s after it (then the level changes)

    def on_poll(t, result):
        if "before" not in seen:
            if check.poll():  # the page is complete: move the target slider
                seen["before"] = result.trace[-1]
                meshcat.SetSliderValue(play.SLIDER_Z, seen["before"]["target"][2] + dz)
        elif "moved" not in seen:
            if t > seen["before"]["t"] + 1.5 - 1e-9:
                seen["moved"] = result.trace[-1]
                seen["z_shown"] = check.slider(play.SLIDER_Z)
                meshcat.SetSliderValue(play.SLIDER_LEVEL, level)
        elif "level_shown" not in seen:  # the browser gets the new value a moment later
            if check.slider(play.SLIDER_LEVEL) == pytest.approx(level):
                seen["level_shown"] = t

    def stop(result):
        return "level_shown" in seen and result.simulated_time > seen["moved"]["t"] + 0.3

    params = play.PlayArmParams(level=0.05, duration=120.0, realtime_rate=0.0, record=True)
    try:
        result = play.run_play_arm(params, meshcat, on_poll=on_poll, stop=stop)
    finally:
        check.close()
    assert "moved" in seen, f"the page never completed ({check.names})"
    assert "level_shown" in seen, "the browser never showed the level set from Python"
    drawn = browser.changed_pixel_fraction(check.png, empty_page_screenshot(tmp_path / "e.png"))
    assert drawn > 0.02, f"only {drawn:.2%} of the live page differs from an empty scene"

    before, moved, after = seen["before"], seen["moved"], result.trace[-1]
    # The browser shows what Python set (to the slider's step of 0.01).
    assert seen["z_shown"] == pytest.approx(before["target"][2] + dz, abs=0.006)
    # The simulation read the sliders: the QP's target moved by the step and the hand followed.
    assert moved["target"] - before["target"] == pytest.approx([0, 0, dz], abs=0.006)
    # (the sign adversary keeps the arm moving: here it rises 0.1-0.16 m in the 1.5 s)
    assert moved["ee"][2] - before["ee"][2] > 0.3 * dz, (before["ee"], moved["ee"])
    # ... and the filter answered the level: its bounds at the probe state came down.
    assert moved["level"] == pytest.approx(0.05) and after["level"] == pytest.approx(level)
    ub_before, ub_after = moved["bounds_at_probe"][1], after["bounds_at_probe"][1]
    assert (ub_after <= ub_before + 1e-12).all() and (ub_after < ub_before - 1.0).sum() >= 6


def test_bad_parameters_fail_before_any_work():
    with pytest.raises(ValueError, match="method"):
        play.PlayArmParams(method="magic")
    with pytest.raises(ValueError, match="level"):
        play.PlayArmParams(level=1.5)
    with pytest.raises(ValueError, match="robot"):
        play.PlayArmParams(robot="r2d2")
    with pytest.raises(ValueError, match=r"record_seconds = 0 s must be finite and > 0"):
        play.PlayArmParams(record_seconds=0)
