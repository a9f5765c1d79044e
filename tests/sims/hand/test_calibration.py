def test_default_calibration_reaches_the_paper_region_for_c_delta():
    """The paper model's calibration (docs/hand.md) makes the paper's D-region (r = 7) reachable on
    the 46-point Delta grid with a clear margin; a 400x squeeze (2 N, the squeeze/inertia ratio of
    0.2 N on the earlier 10x lighter hand) does not."""
    from robust_dexterity.models.hand import HandGeometry
    from robust_dexterity.sims.hand.calibration import region_gamma
    from robust_dexterity.synthesis.dregion import ProgramSpec
    from robust_dexterity.synthesis.scenarios import F_N_NOMINAL, delta_grid

    grid = delta_grid(design_model="paper")
    assert region_gamma(grid.A, grid.B, ProgramSpec()) < -1e-3
    heavy_squeeze = delta_grid(
        geometry=HandGeometry(), normal_force=400 * F_N_NOMINAL, design_model="paper"
    )
    assert region_gamma(heavy_squeeze.A, heavy_squeeze.B, ProgramSpec()) >= 0


def test_a_squeeze_outside_the_friction_cone_is_one_line(capsys):
    """The implemented model refuses a squeeze without friction margin: the sweep says which row."""
    import pytest
    from robust_dexterity.sims.hand.calibration import main

    with pytest.raises(SystemExit) as stop:
        main(["--design-model", "implemented", "--masses", "10", "--squeeze", "0.01"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "squeeze 0.01 N" in err and "friction cone" in err
