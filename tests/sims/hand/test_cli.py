"""`rdex hand info|show` run and report the model's numbers."""

import json

import numpy as np
import pytest
from robust_dexterity.models.hand import Q_EQ
from robust_dexterity.sims import cli


def test_hand_info_json(tmp_path, capsys):
    code = cli.main(
        ["hand", "info", "--json", "--lipschitz-samples", "200", "--out", str(tmp_path)]
    )
    assert code == 0
    info = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(info["grasps"]["q_eq"], Q_EQ)
    for ic in ("IC1", "IC2"):
        grasp = info["grasps"][ic]
        assert np.array(grasp["finger_1"]).shape == (3, 2)
        assert np.array(grasp["finger_2"]).shape == (3, 2)
        assert np.array(grasp["object_corners"]).shape == (4, 2)
        # V-shaped hand: finger 1 (the +x face) has its base right of finger 2's.
        assert grasp["finger_1"][0][0] > grasp["finger_2"][0][0]
    for clear in info["clearances_mm_along_motions"].values():
        assert clear["between_fingers_m"] > 25.0 and clear["link_to_object_m"] > 4.9
    np.testing.assert_allclose(info["grasp_map_G0"][2], [0.0175, 0.0, 0.0175, 0.0])
    a = np.array(info["at_equilibrium"]["A"])
    assert a.shape == (6, 6)
    np.testing.assert_array_equal(a[:3, 3:], np.eye(3))
    assert 0.05 < info["sets"]["xi_acceptance_rate"] < 0.5
    assert info["lipschitz"]["paper"]["L_B"] > 0
    assert info["paper_L_xi"] == [7.4713, 8.0188, 2.7833]
    assert json.loads((tmp_path / "hand" / "info.json").read_text()) == info


def test_hand_info_text(tmp_path, capsys):
    assert cli.main(["hand", "info", "--lipschitz-samples", "100", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "G(0)" in text and "Lipschitz" in text and "acceptance" in text


def test_hand_show_writes_figure_and_replay(tmp_path, capsys):
    code = cli.main(["hand", "show", "--meshcat", "--no-hold", "--json", "--out", str(tmp_path)])
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert (tmp_path / "hand" / "hand_grasps.png").stat().st_size > 10_000
    html = (tmp_path / "hand" / "hand_show.html").read_text()
    assert result["replay"].endswith("hand_show.html") and "<html" in html.lower()
    assert len(html) > 100_000  # self-contained: meshcat's scripts and the recording inline


@pytest.mark.parametrize("sub", ["info", "show"])
def test_hand_subcommand_help(sub, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["hand", sub, "--help"])
    assert exit_info.value.code == 0
    assert "--out" in capsys.readouterr().out
