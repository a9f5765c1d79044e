"""rdex play arm in process: the naive filter breaks a joint limit where the robust one holds;
the disturbance slider changes the robust filter's bounds; a real browser shows the page."""

import os

import pytest
from pydrake.geometry import Meshcat
from robust_dexterity.sims.play import arm as play

from tests import browser
from tests.sims.play.live import BrowserLook, empty_page_screenshot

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


@pytest.mark.skipif(
    browser.find_chromium() is None and not os.environ.get("CI"),
    reason="headless Chromium not installed: `apt-get install chromium` (.ci/run does this)",
)
def test_arm_page_in_a_real_browser(meshcat, tmp_path):
    # Only the screenshot here: with Baxter streaming, Chromium's virtual-time DOM dump does not
    # finish (the hand page's test checks the control panel). record=True: simplified meshes.
    look = BrowserLook(meshcat.web_url(), tmp_path / "arm.png", budget_ms=30000, dom=False)

    def on_poll(t, result):
        look.start()

    params = play.PlayArmParams(duration=300.0, realtime_rate=1.0, record=True)
    play.run_play_arm(params, meshcat, on_poll=on_poll, stop=lambda r: look.done)
    assert look.error is None, look.error
    drawn = browser.changed_pixel_fraction(look.png, empty_page_screenshot(tmp_path / "e.png"))
    assert drawn > 0.01, f"only {drawn:.2%} of the live page differs from an empty scene"


def test_bad_parameters_fail_before_any_work():
    with pytest.raises(ValueError, match="method"):
        play.PlayArmParams(method="magic")
    with pytest.raises(ValueError, match="level"):
        play.PlayArmParams(level=1.5)
    with pytest.raises(ValueError, match="robot"):
        play.PlayArmParams(robot="r2d2")
    with pytest.raises(ValueError, match=r"record_seconds = 0 s must be finite and > 0"):
        play.PlayArmParams(record_seconds=0)
