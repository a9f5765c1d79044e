"""The contact overlay draws each fingertip's force inside its friction cone, and a recorded
replay of the hand's closed loop carries the overlays' animation tracks with the logged forces."""

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.geometry import Meshcat
from pydrake.math import RotationMatrix
from pydrake.systems.analysis import Simulator
from robust_dexterity.models.hand import set_hand_state
from robust_dexterity.sims.hand.closed_loop import (
    ClosedLoopConfig,
    build_closed_loop,
    run_closed_loop,
)
from robust_dexterity.sims.hand.gains import controller_params, nominal_gain
from robust_dexterity.systems.contact_overlay import ContactForceOverlay

from tests import browser

FPS = 30.0  # MeshcatVisualizer's default publish period is 1/30 s (so is the overlay's)


@pytest.fixture(scope="module")
def meshcat():
    return Meshcat()


def test_drawn_forces_push_inward_and_lie_in_the_drawn_cones(meshcat):
    config = ClosedLoopConfig(duration=0.3)
    diagram, h = build_closed_loop(config, controller_params(nominal_gain()), meshcat)
    context = diagram.CreateDefaultContext()
    set_hand_state(
        h.plant, h.plant.GetMyMutableContextFromRoot(context), h.hand, config.q0, config.x_o0
    )
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(0.3)
    contacts = h.overlay.contacts(h.overlay.GetMyContextFromRoot(context))
    mu = config.geometry.friction
    assert [c[0] for c in contacts] == [0, 1]  # both fingertips touch the object
    for _, _point, normal, force in contacts:
        assert np.linalg.norm(normal) == pytest.approx(1.0)
        f_n = force @ normal
        f_t = np.linalg.norm(force - f_n * normal)
        assert f_n > 0.05  # pushes into the object (the squeeze)
        assert f_t <= mu * f_n * (1 + 1e-6)  # inside the cone drawn with the same mu
    assert meshcat.HasPath(h.overlay.force_length_path(0))
    assert meshcat.HasPath(h.overlay.cone_path(1))


def test_closed_loop_replay_records_the_overlays(meshcat, tmp_path):
    meshcat.Delete()
    config = ClosedLoopConfig(duration=0.5)
    result = run_closed_loop(config, controller_params(nominal_gain()), meshcat)
    assert result.metrics["completed"]
    replay = tmp_path / "replay.html"
    replay.write_text(meshcat.StaticHtml())
    tracks = browser.animation_tracks(replay)
    overlay_paths = {path for path, _ in tracks if path.startswith("/contacts/")}
    assert overlay_paths == {
        "/contacts/force_0",
        "/contacts/force_0/length",
        "/contacts/cone_0",
        "/contacts/force_1",
        "/contacts/force_1/length",
        "/contacts/cone_1",
    }
    frame = 12  # t = 0.4 s, on the 1 ms log grid too
    for k in (0, 1):
        for path, name in (
            (f"/contacts/force_{k}", ".position"),
            (f"/contacts/force_{k}", ".quaternion"),
            (f"/contacts/force_{k}", ".visible"),
            (f"/contacts/cone_{k}", ".position"),
            (f"/contacts/cone_{k}", ".visible"),
        ):
            keys = tracks[(path, name)]
            assert len(keys) >= 0.5 * FPS, (path, name, len(keys))
        # The recorded arrow at t = 0.4 s is the logged force on the object at that time.
        scale = {
            key["time"]: key["value"] for key in tracks[(f"/contacts/force_{k}/length", ".scale")]
        }
        quaternion = {
            key["time"]: key["value"] for key in tracks[(f"/contacts/force_{k}", ".quaternion")]
        }
        x, y, z, w = quaternion[frame]
        direction = RotationMatrix(Quaternion(w=w, x=x, y=y, z=z)).matrix()[:, 0]
        i = np.argmin(np.abs(result.times - frame / FPS))
        f_xy = result.contact[i, k, 4:6]
        assert scale[frame][0] == pytest.approx(0.05 * np.linalg.norm(f_xy), rel=1e-3)
        assert direction[:2] == pytest.approx(f_xy / np.linalg.norm(f_xy), abs=1e-3)


def test_bad_parameters_are_refused(meshcat):
    config = ClosedLoopConfig(duration=0.3)
    _, h = build_closed_loop(config, controller_params(nominal_gain()), None)
    tips, obj = h.hand.fingertip_bodies, h.hand.object_body
    with pytest.raises(ValueError, match="mu"):
        ContactForceOverlay(meshcat, tips, obj, mu=0.0)
    with pytest.raises(ValueError, match="plane_normal"):
        ContactForceOverlay(meshcat, tips, obj, mu=0.8, plane_normal=(0, 0, 0))
