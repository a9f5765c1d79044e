"""Constraint generation solves the exact scenario program: same optimum as the direct solve,
verified support scenarios, a certificate over all N. Hand-independent (mass-spring-dampers)."""

import numpy as np
import pytest
from robust_dexterity.synthesis.benchmark_systems import spring_damper_batch
from robust_dexterity.synthesis.constraint_generation import solve_constraint_generation
from robust_dexterity.synthesis.dregion import (
    DRegion,
    ProgramSpec,
    RegionInfeasibleError,
    lmi_max_eigenvalues,
    solve_region_program,
    verify_solution,
)


@pytest.fixture(scope="module")
def batch():
    return spring_damper_batch(150, seed=11, spread=0.35)


@pytest.fixture(scope="module")
def cg60(batch):
    A, B = batch
    return solve_constraint_generation(A[:60], B[:60], ProgramSpec(), n_initial=10)


@pytest.mark.parametrize("n", [60, 150])
def test_equals_the_direct_solve(batch, n):
    A, B = batch[0][:n], batch[1][:n]
    direct = solve_region_program(A, B, ProgramSpec())
    cg = solve_constraint_generation(A, B, ProgramSpec(), n_initial=10, find_support=False)
    assert cg.solution.gamma == pytest.approx(direct.gamma, rel=1e-6)
    assert cg.working_set.size < n  # the point: the SDP never held all scenarios
    verify_solution(A, B, cg.solution, ProgramSpec())


def test_the_working_lmis_alone_give_the_optimum(batch, cg60):
    # The SDP holds (scenario, region LMI) pairs, not whole scenarios: a scenario enters with its
    # violated LMIs only. Those pairs alone reproduce the optimum of all 60 scenarios' LMIs, and
    # they are fewer than three per working-set scenario (the point of keeping pairs).
    A, B = batch[0][:60], batch[1][:60]
    pairs = cg60.working_lmis
    assert pairs.shape[1] == 2 and np.isin(pairs[:, 0], cg60.working_set).all()
    assert len(pairs) < 3 * cg60.working_set.size
    mask = np.zeros((60, 3), dtype=bool)
    mask[pairs[:, 0], pairs[:, 1]] = True
    alone = solve_region_program(A, B, ProgramSpec(), lmi_mask=mask)
    everything = solve_region_program(A, B, ProgramSpec())
    assert alone.gamma == pytest.approx(everything.gamma, rel=1e-6)
    assert cg60.solution.gamma == pytest.approx(everything.gamma, rel=1e-6)


def test_lmi_mask_of_the_wrong_shape_is_refused(batch):
    A, B = batch[0][:4], batch[1][:4]
    with pytest.raises(ValueError, match=r"lmi_mask has shape \(4, 2\).*\(4, 3\)"):
        solve_region_program(A, B, ProgramSpec(), lmi_mask=np.ones((4, 2), dtype=bool))


def test_certificate_is_the_largest_lmi_eigenvalue_over_all_scenarios(batch, cg60):
    A, B = batch[0][:60], batch[1][:60]
    sol = cg60.solution
    lam = lmi_max_eigenvalues(A, B, sol.P, sol.Y, DRegion()) - sol.gamma
    assert cg60.certificate == pytest.approx(lam.max(), abs=1e-12)
    assert cg60.certificate <= 1e-7
    assert max(cg60.max_lmi_eigenvalues.values()) == pytest.approx(cg60.certificate, abs=1e-12)


def test_support_scenarios_are_verified_by_removal(batch, cg60):
    A, B = batch[0][:60], batch[1][:60]
    gamma = cg60.solution.gamma
    assert 1 <= cg60.support.size <= 40  # at most the 40 decision variables
    for i, bound in zip(cg60.support[:3], cg60.support_gammas[:3], strict=True):
        keep = np.arange(60) != i
        without = solve_region_program(A[keep], B[keep], ProgramSpec())
        assert without.gamma < gamma - 1e-6 * abs(gamma)
        assert without.gamma <= bound + 1e-7  # the reported value bounds the optimum from above
    # A working-set scenario that is not of support can be removed without changing the optimum.
    others = np.setdiff1d(cg60.working_set, cg60.support)
    keep = np.arange(60) != others[0]
    without = solve_region_program(A[keep], B[keep], ProgramSpec())
    assert without.gamma == pytest.approx(gamma, rel=1e-5)


def test_removals_in_worker_processes_give_the_same_support(batch, monkeypatch):
    # The removals are independent, so a worker process's answers are this process's; the
    # caller never computes a candidate handed to a worker, so the worker answered the rest.
    import robust_dexterity.synthesis.constraint_generation as cg

    A, B = batch[0][:60], batch[1][:60]
    here = []
    run = cg._RemovalSearch.run
    monkeypatch.setattr(cg._RemovalSearch, "run", lambda self, i: here.append(i) or run(self, i))
    alone = solve_constraint_generation(A, B, ProgramSpec(), n_initial=10)
    removals, here[:] = len(here), []
    pooled = solve_constraint_generation(A, B, ProgramSpec(), n_initial=10, workers=2)
    assert alone.support.size >= 2
    np.testing.assert_array_equal(pooled.support, alone.support)
    np.testing.assert_array_equal(pooled.support_gammas, alone.support_gammas)
    assert pooled.support_extra_sdps == alone.support_extra_sdps
    assert pooled.evaluations == alone.evaluations
    assert 1 <= len(here) < removals  # the worker answered the others


def test_infeasible_region_is_reported_by_name():
    A, B = spring_damper_batch(20, seed=2)
    A[:, 0, :] = 0.0
    A[:, 0, 0] = -0.1
    B[:, 0, :] = 0.0
    with pytest.raises(RegionInfeasibleError, match=r"decay half-plane \(17\)"):
        solve_constraint_generation(A, B, ProgramSpec(), n_initial=5)


def test_bad_arguments():
    A, B = spring_damper_batch(5)
    with pytest.raises(ValueError, match="add_per_round"):
        solve_constraint_generation(A, B, add_per_round=0)
    with pytest.raises(ValueError, match="workers=0 must be a positive integer"):
        solve_constraint_generation(A, B, workers=0)
    with pytest.raises(ValueError, match=r"drop_near must be > 0.*got -1"):
        solve_constraint_generation(A, B, drop_near=-1.0)


@pytest.mark.slow
@pytest.mark.parametrize("n", [16607, 111714])
def test_full_size_programs(n):
    A, B = spring_damper_batch(n, seed=21, spread=0.35)
    cg = solve_constraint_generation(A, B, ProgramSpec(), find_support=True)
    assert cg.certificate <= 1e-7
    verify_solution(A, B, cg.solution, ProgramSpec())
    assert cg.support.size >= 1


def test_presolve_on_a_subsample_gives_the_same_optimum(batch):
    # Generation on 30 random scenarios first, then over all 150 (option presolve): the same
    # optimum as the direct solve, certified over all N.
    A, B = batch
    direct = solve_region_program(A, B, ProgramSpec())
    cg = solve_constraint_generation(A, B, ProgramSpec(), presolve=30, find_support=False)
    assert cg.solution.gamma == pytest.approx(direct.gamma, rel=1e-6)
    assert cg.certificate <= 1e-7
    assert cg.full_passes >= 1  # the certificate pass covered all 150
    verify_solution(A, B, cg.solution, ProgramSpec())


def test_removal_workers_unfreeze_the_heap_when_their_pool_cannot_start():
    # The support search freezes this process' heap for its forked workers; a pool that fails to
    # start must not leave it frozen while the error lives on (its traceback keeps the half-built
    # workers alive, as a caller that logs or re-raises it would).
    import gc

    from robust_dexterity.synthesis import constraint_generation

    before = gc.get_freeze_count()
    try:
        constraint_generation._RemovalWorkers(0, search=None)
    except ValueError as err:
        error = err
    assert "max_workers" in str(error)
    assert gc.get_freeze_count() == before
