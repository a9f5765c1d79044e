"""The hand as drawn and reported: no crossing, no link through the object, numbers in info."""

import numpy as np
import pytest
from robust_dexterity.models.hand import Q_EQ, Q_IC2, XO_EQ, XO_IC2, HandGeometry
from robust_dexterity.sims.hand.scene import grasp_points, hand_clearances, motion_paths


@pytest.mark.parametrize("path", ["IC1->IC2", "IC1 move", "IC2 move"])
def test_fingers_do_not_cross_and_links_stay_out_of_the_object(path):
    clear = hand_clearances(HandGeometry(), motion_paths(41)[path])
    assert clear["between_fingers_m"] > 0.025  # > 3 link widths (8 mm) apart
    # The distal segment ends at the fingertip centre, one radius from the face: nothing closer.
    assert clear["link_to_object_m"] == pytest.approx(HandGeometry().fingertip_radius, abs=1e-9)


def test_the_untilted_hand_crosses_its_fingers():
    """The check can fail: the earlier tau = 0 hand has crossing fingers."""
    crossed = HandGeometry.solved(mount_tilt=0.0)
    assert hand_clearances(crossed, motion_paths(11)["IC1->IC2"])["between_fingers_m"] == 0.0


def test_grasp_points_are_the_contacts():
    g = HandGeometry()
    for q, x_o in ((Q_EQ, XO_EQ), (Q_IC2, XO_IC2)):
        pts = grasp_points(q, x_o, g)
        tip_1, tip_2 = np.array(pts.finger_1[2]), np.array(pts.finger_2[2])
        np.testing.assert_allclose(
            tip_1, (x_o[:2] + np.array([g.r0 + g.fingertip_radius, 0])) * 1e3, atol=1e-6
        )
        np.testing.assert_allclose(
            tip_2, (x_o[:2] - np.array([g.r0 + g.fingertip_radius, 0])) * 1e3, atol=1e-6
        )
        corners = np.array(pts.object_corners)
        assert corners.shape == (4, 2)
        np.testing.assert_allclose(corners.mean(axis=0), x_o[:2] * 1e3, atol=1e-9)
