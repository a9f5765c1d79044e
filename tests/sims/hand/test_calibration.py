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
