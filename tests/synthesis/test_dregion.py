"""D-region LMIs (17)-(21): region geometry, the normalised program, verification and diagnosis.

Runs on perturbed mass-spring-dampers (tests/scenario_fixtures.py), never on the hand model.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from robust_dexterity.synthesis.benchmark_systems import spring_damper_batch
from robust_dexterity.synthesis.dregion import (
    DRegion,
    LMISolution,
    ProgramSpec,
    RegionInfeasibleError,
    VerificationError,
    closed_loop_poles,
    decay_matrix,
    disk_matrix,
    lmi_max_eigenvalues,
    lmi_violations,
    make_solver,
    pole_region_margins,
    sector_hermitian,
    sector_matrix,
    solve_region_program,
    verify_solution,
)
from robust_dexterity.synthesis.lmi_kernel import _cholesky_ok, _hermitian_cholesky_ok, screen

REGION = DRegion()


def test_region_defaults_and_damping():
    assert (REGION.alpha, REGION.theta_deg, REGION.r) == (0.5, 30.0, 7.0)
    assert REGION.min_damping == pytest.approx(0.866, abs=1e-3)  # Sec. IV-C: zeta ~ 0.86


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"r": 0.4}, "disk"),
        ({"theta_deg": 95}, "theta_deg"),
        ({"alpha": -1}, "alpha"),
        ({"r": float("nan")}, "finite"),
    ],
)
def test_bad_region_is_a_clear_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DRegion(**kwargs)


def test_empty_region_names_both_regions():
    with pytest.raises(ValueError, match=r"disk \(18\).*decay half-plane \(17\)"):
        DRegion(alpha=0.5, r=0.4)


def _block_normal(a: float, b: float) -> np.ndarray:
    """A normal 2x2 matrix with eigenvalues a +- i b."""
    return np.array([[a, b], [-b, a]])


@settings(max_examples=300, deadline=None)
@given(
    a=st.floats(-12, 2),
    b=st.floats(-12, 12),
    theta=st.floats(5, 85),
    alpha=st.floats(0, 3),
    r=st.floats(3.5, 15),
)
def test_lmis_with_identity_p_characterise_normal_poles(a, b, theta, alpha, r):
    """With P = I and a normal X the three LMIs hold exactly when the poles a +- ib lie in the
    half-plane, the disk and the sector |Im s| < -Re s tan(theta): Chilali & Gahinet (1996)."""
    region = DRegion(alpha=alpha, theta_deg=theta, r=r)
    X = _block_normal(a, b)[None]
    P = np.eye(2)
    pole = np.array([complex(a, b)])
    margins = pole_region_margins(pole, region)[0]
    lam = [
        np.linalg.eigvalsh(decay_matrix(X, P, region))[0, -1],
        np.linalg.eigvalsh(disk_matrix(X, P, region))[0, -1],
        np.linalg.eigvalsh(sector_matrix(X, region))[0, -1],
    ]
    for value, margin in zip(lam, margins, strict=True):
        if abs(margin) > 1e-6:
            assert (value < 0) == (margin > 0)
    # Sector eigenvalues are 2 (a sin th +- |b| cos th): the printed sin/cos placement.
    th = math.radians(theta)
    assert lam[2] == pytest.approx(2 * (a * math.sin(th) + abs(b) * math.cos(th)), abs=1e-9)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 10_000), theta=st.floats(5, 85))
def test_sector_hermitian_has_the_eigenvalues_of_the_real_form(seed, theta):
    X = np.random.default_rng(seed).normal(size=(3, 6, 6))
    region = DRegion(theta_deg=theta)
    real = np.linalg.eigvalsh(sector_matrix(X, region))
    herm = np.linalg.eigvalsh(sector_hermitian(X, region))
    np.testing.assert_allclose(real[:, ::2], herm, atol=1e-10)
    np.testing.assert_allclose(real[:, 1::2], herm, atol=1e-10)


@pytest.fixture(scope="module")
def batch():
    return spring_damper_batch(30, seed=3)


@pytest.fixture(scope="module")
def solved(batch):
    A, B = batch
    return solve_region_program(A, B, ProgramSpec())


def test_normalised_program_solves_and_verifies(batch, solved):
    A, B = batch
    spec = ProgramSpec()
    assert solved.gamma < 0
    report = verify_solution(A, B, solved, spec)
    assert report["max_lmi_violation"] <= 1e-7
    assert report["min_pole_margin"] > 0
    # The mu-bounds of (27) hold: 0 < P <= mu I, ||Y|| <= mu.
    eig = np.linalg.eigvalsh(solved.P)
    assert eig[0] > 0 and eig[-1] <= 1 + 1e-7
    assert np.linalg.norm(solved.Y, 2) <= 1 + 1e-7
    # Sign convention u = e - L_c x: the poles of A - B L_c are in the region, those of A + B L_c not.
    poles = closed_loop_poles(A, B, solved.gain)
    assert (pole_region_margins(poles, spec.region) > 0).all()
    wrong = closed_loop_poles(A, B, -solved.gain)
    assert not (pole_region_margins(wrong, spec.region) > 0).all()


def test_program_without_normalisation_is_homogeneous(batch, solved):
    """Why (27) is needed: scaling a feasible point by t > 1 keeps every LMI and lowers gamma."""
    A, B = batch
    for t in (2.0, 10.0):
        lam = lmi_max_eigenvalues(A, B, t * solved.P, t * solved.Y, REGION)
        assert (lam <= t * solved.gamma + 1e-6 * t).all()
        assert t * solved.gamma < solved.gamma


def test_verification_names_the_scenario_that_fails(batch, solved):
    A, B = batch
    A_bad, B_bad = A.copy(), B.copy()
    A_bad[7] = A[7] + 3.0 * np.eye(6)  # scenario 7 now far more unstable
    with pytest.raises(VerificationError, match="scenario 7"):
        verify_solution(A_bad, B_bad, solved, ProgramSpec())


def test_verification_catches_an_inaccurate_solution_labelled_as_found(batch, solved):
    A, B = batch
    fake = LMISolution(solved.P, solved.Y * 3.0, solved.gamma, "clarabel", "kSolutionFound", 0, 30)
    with pytest.raises(VerificationError, match="scenario"):
        verify_solution(A, B, fake, ProgramSpec())
    fake = LMISolution(solved.P, solved.Y, 0.01, "scs", "kSolutionFound", 0, 30)
    with pytest.raises(VerificationError, match=r"gamma < 0 \(21\)"):
        verify_solution(A, B, fake, ProgramSpec())


def test_unreachable_region_names_the_failing_lmi():
    """An uncontrollable mode at -0.1 can never satisfy Re s < -0.5: the decay LMI is named."""
    A, B = spring_damper_batch(4, seed=5)
    A[:, 0, :] = 0.0
    A[:, 0, 0] = -0.1
    B[:, 0, :] = 0.0
    with pytest.raises(RegionInfeasibleError, match=r"decay half-plane \(17\)") as info:
        solve_region_program(A, B, ProgramSpec())
    assert "disk" not in info.value.args[0].split("failing:")[1]


def test_margin_tightens_the_program(batch):
    A, B = batch
    plain = solve_region_program(A[:8], B[:8], ProgramSpec())
    tight = solve_region_program(A[:8], B[:8], ProgramSpec(margin=0.01), require_region=False)
    assert tight.gamma > plain.gamma
    lam = lmi_max_eigenvalues(A[:8], B[:8], tight.P, tight.Y, REGION)
    assert (lam <= tight.gamma - 0.01 + 1e-7).all()


def test_solver_selection():
    with pytest.raises(ValueError, match="valid: clarabel, scs, csdp, mosek"):
        make_solver("gurobi")
    from pydrake.solvers import MosekSolver

    if not MosekSolver().enabled():
        with pytest.raises(ValueError, match="license"):
            make_solver("mosek")
    assert make_solver("SCS").solver_id().name() == "SCS"


def test_scs_solution_is_verified_independently():
    A, B = spring_damper_batch(2, seed=9)
    sol = solve_region_program(A, B, ProgramSpec(), solver="scs")
    # SCS is a first-order method: its answer is checked at its own accuracy, and a tighter
    # tolerance than it reaches is rejected rather than trusted.
    report = verify_solution(A, B, sol, ProgramSpec(), tol=1e-4)
    assert report["min_pole_margin"] > 0
    lam = lmi_max_eigenvalues(A, B, sol.P, sol.Y, REGION)
    worst = float((lam - sol.gamma).max())
    if worst > 1e-12:
        with pytest.raises(VerificationError, match="scenario"):
            verify_solution(A, B, sol, ProgramSpec(), tol=worst / 2)


def test_bad_batch_shapes():
    with pytest.raises(ValueError, match=r"\(N, n, m\)"):
        solve_region_program(np.zeros((3, 6, 6)), np.zeros((2, 6, 3)))


@pytest.mark.parametrize("dtype", [float, complex])
def test_cholesky_screen_agrees_with_eigenvalues(dtype):
    # 20000 random Hermitian 6 x 6 matrices, shifted so that about half are positive definite,
    # plus near-singular ones on both sides of 0.
    rng = np.random.default_rng(3)
    n, c = 6, 20000
    G = rng.normal(size=(c, n, n))
    if dtype is complex:
        G = G + 1j * rng.normal(size=(c, n, n))
    H = G @ np.conj(np.swapaxes(G, -1, -2))
    lam_min = np.linalg.eigvalsh(H)[:, 0]
    shift = np.median(lam_min) * np.ones(c)
    shift[:200] = lam_min[:200] + 1e-6 * np.abs(lam_min[:200]) * np.sign(rng.normal(size=200))
    M = H - shift[:, None, None] * np.eye(n)
    expected = np.linalg.eigvalsh(M)[:, 0] > 0
    if dtype is complex:
        got = [_hermitian_cholesky_ok(m.real.copy(), m.imag.copy(), n) for m in M]
    else:
        got = [_cholesky_ok(m.copy(), n) for m in M]
    assert 0.3 < expected.mean() < 0.7
    np.testing.assert_array_equal(got, expected)


def test_screened_violations_are_exact_near_active_and_upper_bounds_below():
    A, B = spring_damper_batch(3000, seed=5, spread=0.35)
    sol = solve_region_program(A[:20], B[:20], ProgramSpec())
    for scale in (0.97, 1.0, 1.03):  # violated, at and inside the optimum of the 20
        P, Y, level = scale * sol.P, scale * sol.Y, scale * sol.gamma
        floor = 1e-3 * abs(level)
        exact = lmi_max_eigenvalues(A, B, P, Y, REGION) - level
        got = lmi_violations(A, B, P, Y, level, REGION, floor=floor, chunk=700)
        near = exact >= -floor
        assert near.any() and (~near).any()
        np.testing.assert_allclose(got[near], exact[near], rtol=0, atol=1e-12)
        assert (got[~near] >= exact[~near] - 1e-12).all()
        assert (got[~near] <= -floor + 1e-12).all()


def _screen_inputs(A, B, P, Y, level, floor):
    s = level - floor
    R = REGION.r * P + s * np.eye(P.shape[0])
    l_inv = np.linalg.inv(np.linalg.cholesky(R))
    shift = s * np.eye(P.shape[0]) - 2.0 * REGION.alpha * P
    trig = (math.sin(REGION.theta), math.cos(REGION.theta))
    return (A, B, P, Y, shift, s, *trig, R, l_inv, True, REGION.r)


def test_screen_in_threads_equals_one_thread_and_ranks_by_lower_bounds():
    # The threaded screen gives the same decisions and ranking values as one thread, and where an
    # LMI fails, its ranking value is a lower bound of lambda_max (Rayleigh quotients).
    A, B = spring_damper_batch(3000, seed=5, spread=0.35)
    sol = solve_region_program(A[:20], B[:20], ProgramSpec())
    P, Y, level = 0.97 * sol.P, 0.97 * sol.Y, 0.97 * sol.gamma
    args = _screen_inputs(A, B, P, Y, level, 1e-3 * abs(level))
    fail, proxy = screen(*args, threads=1)
    fail3, proxy3 = screen(*args, threads=3)
    np.testing.assert_array_equal(fail3, fail)
    np.testing.assert_array_equal(proxy3[fail], proxy[fail])
    exact = lmi_max_eigenvalues(A, B, P, Y, REGION)
    assert 100 < fail.sum() < fail.size
    assert (proxy[fail] <= exact[fail] + 1e-12).all()


def test_capped_ranking_evaluates_the_largest_bounds_and_marks_the_rest_unknown():
    A, B = spring_damper_batch(3000, seed=5, spread=0.35)
    sol = solve_region_program(A[:20], B[:20], ProgramSpec())
    P, Y, level = 0.97 * sol.P, 0.97 * sol.Y, 0.97 * sol.gamma
    floor = 1e-3 * abs(level)
    full = lmi_violations(A, B, P, Y, level, REGION, floor=floor)
    capped = lmi_violations(A, B, P, Y, level, REGION, floor=floor, exact_limit=50)
    fail, proxy = screen(*_screen_inputs(A, B, P, Y, level, floor))
    assert (fail.sum(axis=0) > 50).any()  # the cap is exercised
    for k in range(3):
        unknown = np.isinf(capped[:, k])
        if fail[:, k].sum() <= 50:
            assert not unknown.any()
            continue
        assert (~unknown & fail[:, k]).sum() == 50
        # the evaluated ones are exact, and their bounds are the 50 largest of the failures
        np.testing.assert_array_equal(capped[~unknown, k], full[~unknown, k])
        assert proxy[~unknown & fail[:, k], k].min() >= proxy[unknown, k].max()
