"""rdex play hand in process: sliders moved from Python change the simulation; a region change
installs a certified gain and an infeasible region installs none; a real browser shows the page."""

import dataclasses
import os

import numpy as np
import pytest
from pydrake.geometry import Meshcat, Role
from robust_dexterity.sims.common import save_replay
from robust_dexterity.sims.hand.closed_loop import ClosedLoopConfig
from robust_dexterity.sims.hand.gains import controller_params, nominal_gain
from robust_dexterity.sims.play import hand as play
from robust_dexterity.sims.play.resynth import certified_gain
from robust_dexterity.synthesis.dregion import (
    DRegion,
    closed_loop_poles,
    pole_region_margins,
)
from robust_dexterity.synthesis.scenarios import delta_grid
from robust_dexterity.systems.object_controller import ObjectStateFeedback

from tests import browser
from tests.sims.play.live import CONTROL_NAMES_JS, PageCheck, empty_page_screenshot

needs_browser = pytest.mark.skipif(
    browser.find_chromium() is None and not os.environ.get("CI"),
    reason="headless Chromium not installed: `apt-get install chromium` (.ci/run does this)",
)


@pytest.fixture(scope="module")
def meshcat():
    return Meshcat()


def test_target_slider_moves_the_object(meshcat):
    x0 = play.INITIAL_CONDITIONS[1][1]
    goal_mm = x0[0] * 1e3 + 8.0

    def on_poll(t, result):
        if abs(t - 0.2) < 1e-6:
            meshcat.SetSliderValue(play.SLIDER_X, goal_mm)

    result = play.run_play_hand(
        play.PlayHandParams(duration=1.6, realtime_rate=0.0), meshcat, on_poll=on_poll
    )
    first, last = result.trace[0], result.trace[-1]
    assert first["target"][0] == pytest.approx(x0[0])
    assert last["target"][0] == pytest.approx(goal_mm * 1e-3)
    # The object follows: 1.4 s after the step (time constant 0.3 s) it has covered most of it.
    moved = last["pose"][0] - first["pose"][0]
    assert moved > 0.7 * 8e-3, f"the object moved {moved * 1e3:.2f} mm of 8 mm"
    assert result.events == [] or all(e["kind"] != "episode restarted" for e in result.events)


def test_a_swapped_gain_and_squeeze_act_on_the_torque():
    """After update_params the tick computes exactly what a controller built with the new
    parameters computes (the per-tick fast path must not keep the old gain or squeeze)."""
    config = ClosedLoopConfig()
    params = controller_params(nominal_gain(), normal_force=0.2)
    new = {"gain": 1.7 * nominal_gain(), "normal_force": 0.5}

    def torque(controller):
        context = controller.CreateDefaultContext()
        hand = np.concatenate(
            [config.q0 + np.array([0.02, -0.01, 0.015, 0.01]), [0.1, -0.2, 0.05, 0.0]]
        )
        controller.GetInputPort("hand_state").FixValue(context, hand)
        reference = np.concatenate([config.x_o0 + np.array([3e-3, -2e-3, 0.05]), np.zeros(3)])
        controller.GetInputPort("reference").FixValue(context, reference)
        controller.ExecuteInitializationEvents(context)
        return controller.GetOutputPort("joint_torque").Eval(context).copy()

    live = play.LiveGainFeedback(params)
    before = torque(live)
    live.update_params(**new)
    expected = torque(ObjectStateFeedback(dataclasses.replace(params, **new)))
    assert torque(live) == pytest.approx(expected, rel=1e-12, abs=1e-15)
    assert np.abs(expected - before).max() > 1e-3  # the swap changed the torque


def test_delta_slider_restarts_the_episode_at_the_new_contact(meshcat):
    def on_poll(t, result):
        if abs(t - 0.1) < 1e-6:
            meshcat.SetSliderValue(play.SLIDER_DELTA, 3.0)

    result = play.run_play_hand(
        play.PlayHandParams(duration=0.3, realtime_rate=0.0), meshcat, on_poll=on_poll
    )
    restarts = [e for e in result.events if e["kind"] == "episode restarted"]
    assert len(restarts) == 1 and restarts[0]["delta_mm"] == 3.0
    assert result.episodes == 2


@needs_browser
def test_hand_page_in_a_real_browser(meshcat, tmp_path):
    """The live page in headless Chromium: the hand is drawn and the control panel has every
    control and the status line; a target slider moved from Python shows in the page and the
    object follows it."""
    _, h = play.build_play_hand(play.PlayHandParams(), meshcat)
    meshes = len(h.scene_graph.model_inspector().GetAllGeometryIds(Role.kIllustration))
    controls = (
        play.SLIDER_DELTA,
        play.SLIDER_X,
        play.SLIDER_Y,
        play.SLIDER_THETA,
        play.SLIDER_SQUEEZE,
        play.SLIDER_CONTROLLER,
        play.SLIDER_ALPHA,
        play.SLIDER_R,
        play.SLIDER_SECTOR,
        play.BUTTON_RESTART,
    )
    check = PageCheck(meshcat.web_url(), tmp_path / "hand.png", controls, meshes)
    step_mm = 8.0
    seen = {}

    def on_poll(t, result):
        if "before" not in seen:
            if check.poll():
                seen["before"] = result.trace[-1]
                meshcat.SetSliderValue(play.SLIDER_X, seen["before"]["target"][0] * 1e3 + step_mm)
        elif "shown" not in seen:  # the browser gets the new value a moment later
            goal_mm = seen["before"]["target"][0] * 1e3 + step_mm
            if check.slider(play.SLIDER_X) == pytest.approx(goal_mm, abs=0.26):  # step 0.5 mm
                seen["shown"] = t

    def stop(result):
        return "shown" in seen and result.simulated_time > seen["before"]["t"] + 1.4

    params = play.PlayHandParams(duration=60.0, realtime_rate=0.0)
    try:
        result = play.run_play_hand(params, meshcat, on_poll=on_poll, stop=stop)
    finally:
        check.close()
    assert "before" in seen, f"the page never completed: {check.mesh_count} meshes, {check.names}"
    assert any(n.startswith(play.STATUS_PREFIX) for n in check.names), check.names
    drawn = browser.changed_pixel_fraction(check.png, empty_page_screenshot(tmp_path / "e.png"))
    assert drawn > 0.02, f"only {drawn:.2%} of the live page differs from an empty scene"

    before, after = seen["before"], result.trace[-1]
    goal = before["target"][0] + step_mm * 1e-3
    assert "shown" in seen, "the browser never showed the target set from Python"
    assert after["target"][0] == pytest.approx(goal, abs=0.3e-3)
    moved = after["pose"][0] - before["pose"][0]
    assert moved > 0.6 * step_mm * 1e-3, f"the object moved {moved * 1e3:.2f} of {step_mm} mm"
    assert result.episodes == 1


def test_recorded_replay_has_the_force_and_cone_overlays(meshcat, tmp_path):
    """The replay animates the contact overlays: the squeeze raised mid-recording shows as longer
    force arrows later in the replay, in the HTML's animation tracks and in a browser seeking it."""

    def on_poll(t, result):
        if abs(t - 0.5) < 1e-6:
            meshcat.SetSliderValue(play.SLIDER_SQUEEZE, 0.5)

    params = play.PlayHandParams(duration=1.6, realtime_rate=0.0, record=True, squeeze=0.2)
    result = play.run_play_hand(params, meshcat, on_poll=on_poll)
    assert [e["normal_force"] for e in result.events if e["kind"] == "squeeze"] == [0.5]
    replay = save_replay(meshcat, tmp_path / "play_hand.html")
    assert replay.stat().st_size <= 10e6
    tracks = browser.animation_tracks(replay)
    early, late = 9, 45  # frames at 30 /s: 0.3 s (squeeze 0.2 N) and 1.5 s (0.5 N)
    lengths = {}
    for k in (0, 1):
        force, cone = f"/play/contacts/force_{k}", f"/play/contacts/cone_{k}"
        for path, name in (
            (force, ".position"),
            (force, ".quaternion"),
            (force, ".visible"),
            (cone, ".position"),
            (cone, ".quaternion"),
            (cone, ".visible"),
        ):
            assert len(tracks[(path, name)]) >= 1.5 * 30, (path, name)
        scale = {key["time"]: key["value"][0] for key in tracks[(f"{force}/length", ".scale")]}
        lengths[k] = (scale[early], scale[late])
        # 0.05 m per N of |f| >= the squeeze (the normal force), and inside the cone's bound.
        mu = 0.8
        assert 0.05 * 0.2 * 0.9 < scale[early] < 0.05 * 0.2 * np.hypot(1, mu) * 1.5
        assert 0.05 * 0.5 * 0.9 < scale[late] < 0.05 * 0.5 * np.hypot(1, mu) * 1.5
    if browser.find_chromium() is None and not os.environ.get("CI"):
        return
    with browser.LivePage(replay.as_uri()) as page:
        page.wait_for("typeof viewer !== 'undefined' && viewer.animator.actions.length > 0")
        for k in (0, 1):
            for frame, recorded in zip((early, late), lengths[k], strict=True):
                shown = page.evaluate(
                    f"(() => {{ viewer.animator.pause(); viewer.animator.seek({frame / 30});"
                    f" const f = viewer.scene_tree.find(['play', 'contacts', 'force_{k}']);"
                    " return [f.find(['length']).object.scale.x, f.object.visible]; })()"
                )
                assert shown == [pytest.approx(recorded, rel=1e-6), True], (k, frame)


# ~50 s on an idle machine: two background syntheses (one infeasible) while a browser watches.
def test_region_change_installs_only_certified_gains(meshcat, tmp_path):
    """C^Delta for the paper's region is synthesized in the background and installed; then an
    infeasible region (alpha = 5 inside a disk r = 6) is refused and the gain stays. A browser on
    the live page (polled over DevTools, so it never blocks the loop) shows the refusal."""
    infeasible = DRegion(alpha=5.0, theta_deg=30.0, r=6.0)
    watch = browser.find_chromium() is not None or bool(os.environ.get("CI"))
    controls = (play.SLIDER_X, play.SLIDER_DELTA, play.SLIDER_SQUEEZE, play.SLIDER_ALPHA)
    check = PageCheck(meshcat.web_url(), tmp_path / "hand.png", controls, meshes=1)
    phase = {"asked_infeasible": False, "status_shown": None}

    def on_poll(t, result):
        if result.installed and not phase["asked_infeasible"]:
            meshcat.SetSliderValue(play.SLIDER_ALPHA, infeasible.alpha)
            meshcat.SetSliderValue(play.SLIDER_R, infeasible.r)
            phase["asked_infeasible"] = True
        if watch and check.poll() and result.refused:
            names = check.page.evaluate(CONTROL_NAMES_JS) or []
            shown = [n for n in names if n.startswith(play.STATUS_PREFIX)]
            if shown and "NOT certified" in shown[0]:
                phase["status_shown"] = shown[0]

    def done(result):
        return bool(result.refused) and (phase["status_shown"] is not None or not watch)

    params = play.PlayHandParams(
        controller="delta", duration=600.0, realtime_rate=1.0, debounce=0.0
    )
    try:
        result = play.run_play_hand(params, meshcat, on_poll=on_poll, stop=done)
    finally:
        check.close()

    (installed,) = result.installed
    assert installed["controller"] == "delta" and installed["gamma"] < 0
    (refused,) = result.refused
    assert "infeasible" in refused["reason"]
    assert "NOT certified" in result.status and "kept C^Delta" in result.status
    # The gain in the controller is the certified one: every grid scenario's poles in the region.
    grid = delta_grid()
    poles = closed_loop_poles(grid.A, grid.B, result.gain)
    assert (pole_region_margins(poles, DRegion()) > 0).all()
    # The simulation kept running while the worker synthesized.
    assert result.simulated_time > 1.0

    if watch:
        assert "kept C^Delta" in phase["status_shown"], phase["status_shown"]
        assert all(c in check.names for c in controls), check.names
        drawn = browser.changed_pixel_fraction(check.png, empty_page_screenshot(tmp_path / "e.png"))
        assert drawn > 0.02, f"only {drawn:.2%} of the live page differs from an empty scene"


@pytest.mark.parametrize("controller", ["delta", "feas"])
def test_certified_gain_is_verified(controller):
    # The re-synthesis the region sliders start: C^Delta on the grid, C^Xi on its Xi scenarios.
    gain = certified_gain(controller, DRegion(alpha=1.0, theta_deg=40.0, r=6.0))
    assert gain.max_lmi_violation <= 1e-7 and gain.min_pole_margin > 0
    assert gain.gain.shape == (3, 6) and np.isfinite(gain.gain).all()
    with pytest.raises(ValueError, match="controller"):
        certified_gain("opt", DRegion())


def test_bad_parameters_fail_before_any_work():
    with pytest.raises(ValueError, match="delta"):
        play.PlayHandParams(delta_mm=9.0)
    with pytest.raises(ValueError, match="controller"):
        play.PlayHandParams(controller="pid")
    with pytest.raises(ValueError, match="squeeze"):
        play.PlayHandParams(squeeze=0.0)
