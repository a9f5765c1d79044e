"""Scenario samplers of Delta and Xi: shapes, ranges, seeds, nesting and bad input."""

import numpy as np
import pytest
from robust_dexterity.models.hand import XO_EQ
from robust_dexterity.synthesis.grasp import DELTA_RANGE
from robust_dexterity.synthesis.hand_dynamics import OperatingPoints, equilibrium_torques, linearize
from robust_dexterity.synthesis.scenarios import (
    NORMAL_FORCE_RANGE,
    POSE_BOX,
    Q_BOX,
    Y_RANGE,
    delta_grid,
    in_joint_box,
    sample_scenarios,
)


@pytest.fixture(scope="module")
def xi_batch():
    return sample_scenarios("xi", 3000, seed=7, design_model="paper")


def test_delta_grid_is_the_papers_grid():
    grid = delta_grid(design_model="paper")
    assert grid.A.shape == (46, 6, 6) and grid.B.shape == (46, 6, 3)
    np.testing.assert_allclose(np.diff(grid.delta), 0.0002)
    assert grid.delta[0] == DELTA_RANGE[0] and grid.delta[-1] == pytest.approx(DELTA_RANGE[1])
    np.testing.assert_allclose(grid.x_o, np.tile(XO_EQ, (46, 1)))
    # Each grid point is an equilibrium of its own grasp: no offset.
    np.testing.assert_allclose(grid.V, 0.0, atol=1e-9)
    # Only the contact-2 moment arm changes B: its rows differ across the grid.
    assert np.ptp(grid.B[:, 5, :], axis=0).max() > 0


def test_xi_shapes_and_ranges(xi_batch):
    s = xi_batch
    n = len(s)
    assert s.A.shape == (n, 6, 6) and s.B.shape == (n, 6, 3) and s.V.shape == (n, 6)
    assert s.q.shape == (n, 4) and s.x_o.shape == (n, 3) and s.tau.shape == (n, 4)
    assert in_joint_box(s.q).all()
    assert (s.q >= Q_BOX[0]).all() and (s.q <= Q_BOX[1]).all()
    assert (s.x_o[:, 1] >= Y_RANGE[0]).all() and (s.x_o[:, 1] <= Y_RANGE[1]).all()
    assert (s.delta >= DELTA_RANGE[0]).all() and (s.delta <= DELTA_RANGE[1]).all()
    assert (s.normal_force >= NORMAL_FORCE_RANGE[0]).all()
    assert (s.normal_force <= NORMAL_FORCE_RANGE[1]).all()
    assert 0.05 < s.acceptance_rate < 0.5
    assert s.tau_eq is s.tau and s.q_star is s.q and s.x_o_star is s.x_o
    # Structure of the linear models: [[0, I], [*, 0]] and [[0], [*]].
    np.testing.assert_array_equal(s.A[:, :3, :3], 0.0)
    np.testing.assert_array_equal(s.A[:, :3, 3:], np.broadcast_to(np.eye(3), (n, 3, 3)))
    np.testing.assert_array_equal(s.A[:, 3:, 3:], 0.0)
    np.testing.assert_array_equal(s.B[:, :3], 0.0)
    assert np.isfinite(s.A).all() and np.isfinite(s.B).all()


def test_only_the_joint_box_truncates_the_pose_box(xi_batch):
    """Accepted x and theta stay clear of the proposal box edges (y is the paper's range)."""
    lo, hi = POSE_BOX
    span = hi - lo
    assert (xi_batch.x_o[:, [0, 2]].min(axis=0) > lo[[0, 2]] + 0.05 * span[[0, 2]]).all()
    assert (xi_batch.x_o[:, [0, 2]].max(axis=0) < hi[[0, 2]] - 0.05 * span[[0, 2]]).all()


def test_scenarios_are_the_linearization_of_their_parameters(xi_batch):
    points = OperatingPoints(xi_batch.x_o[:50], xi_batch.tau[:50], xi_batch.delta[:50])
    a, b, _ = linearize(points)
    np.testing.assert_array_equal(a, xi_batch.A[:50])
    np.testing.assert_array_equal(b, xi_batch.B[:50])
    tau = equilibrium_torques(points.x_o, points.delta, xi_batch.normal_force[:50])
    np.testing.assert_allclose(tau, xi_batch.tau[:50])


@pytest.mark.parametrize("kind", ["xi", "delta"])
def test_seeds_reproduce_and_samples_nest(kind, xi_batch):
    big = xi_batch if kind == "xi" else sample_scenarios(kind, 3000, seed=7, design_model="paper")
    for n in (1, 17, 2500):  # 2500 spans several proposal chunks of Xi
        small = sample_scenarios(kind, n, seed=7, design_model="paper")
        np.testing.assert_array_equal(small.A, big.A[:n])
        np.testing.assert_array_equal(small.B, big.B[:n])
        np.testing.assert_array_equal(small.delta, big.delta[:n])
    other = sample_scenarios(kind, 17, seed=8, design_model="paper")
    assert not np.array_equal(other.delta, big.delta[:17])


def test_delta_scenarios_are_at_the_design_equilibrium():
    s = sample_scenarios("delta", 200, seed=3, design_model="paper")
    np.testing.assert_allclose(s.x_o, np.tile(XO_EQ, (200, 1)))
    assert (s.delta >= DELTA_RANGE[0]).all() and (s.delta <= DELTA_RANGE[1]).all()
    assert np.ptp(s.delta) > 0.008  # spreads over Delta


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("grid", 10), "kind"),
        (("xi", 0), "positive integer"),
        (("xi", 2.5), "positive integer"),
        (("xi", 10, -1), "seed"),
    ],
)
def test_bad_sampler_input(args, match):
    with pytest.raises(ValueError, match=match):
        sample_scenarios(*args)


def test_bad_grid_input():
    with pytest.raises(ValueError, match="integer >= 2"):
        delta_grid(1)


def test_paper_units_keep_the_poles(xi_batch):
    from robust_dexterity.synthesis.scenarios import in_paper_units

    a, b, v = in_paper_units(xi_batch.A[:20], xi_batch.B[:20], xi_batch.V[:20])
    gain = np.random.default_rng(0).normal(size=(3, 6))
    for k in range(20):
        # u_SI = -K_SI x_SI  <=>  u_paper = -(S K_SI T^-1) x_paper: same closed-loop poles.
        t = np.diag([1e3, 1e3, 1.0, 1e3, 1e3, 1.0])
        s = np.diag([1.0, 1.0, 1e3])
        k_paper = s @ gain @ np.linalg.inv(t)
        poles_si = np.sort_complex(np.linalg.eigvals(xi_batch.A[k] - xi_batch.B[k] @ gain))
        poles_paper = np.sort_complex(np.linalg.eigvals(a[k] - b[k] @ k_paper))
        np.testing.assert_allclose(poles_paper, poles_si, rtol=1e-8, atol=1e-8)
    assert v.shape == (20, 6)


def test_bad_squeeze_is_refused():
    from robust_dexterity.synthesis.scenarios import delta_grid, sample_scenarios

    with pytest.raises(ValueError, match="normal_force"):
        delta_grid(normal_force=0.0)
    with pytest.raises(ValueError, match="normal_force_range"):
        sample_scenarios("xi", 4, normal_force_range=(0.02, 0.01))


def test_implemented_model_scenarios():
    """The default design model: law (3) linearized (tests/synthesis/test_implemented_model.py),
    the loop's squeeze (0.2 N on the grid, 0.1-0.4 N over Xi); lean batches keep A and B only."""
    grid = delta_grid()
    assert grid.design_model == "implemented"
    np.testing.assert_allclose(grid.normal_force, 0.2)
    # At delta = 0 the law leaves no stiffness (the squeeze is in ker G): A = [[0, C_p C_v^-1],
    # [0, 0]] in the estimate's coordinates, all six poles at 0 (no saddle).
    k = int(np.argmin(np.abs(grid.delta)))
    assert abs(grid.delta[k]) < 1e-12
    np.testing.assert_allclose(grid.A[k, 3:, :3], 0.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.eigvals(grid.A[k]), 0.0, atol=1e-6)
    xi = sample_scenarios("xi", 300, seed=7)
    assert (xi.normal_force >= 0.1).all() and (xi.normal_force <= 0.4).all()
    lean = sample_scenarios("xi", 300, seed=7, lean=True)
    np.testing.assert_array_equal(lean.A, xi.A)
    np.testing.assert_array_equal(lean.B, xi.B)
    assert lean.x_o is None and lean.V is None
    with pytest.raises(ValueError, match="design_model"):
        sample_scenarios("xi", 3, design_model="torque")


@pytest.mark.parametrize(("lean", "ahead"), [(True, 1), (False, None)])
def test_worker_processes_give_the_same_scenarios_bit_for_bit(lean, ahead, monkeypatch):
    """Chunks computed in this process and a worker process, merged in chunk order, and the last
    chunk truncated as in one process: every field and the acceptance rate are identical (20 000
    scenarios, about 22 chunks: the last one partial). With ``ahead`` 1 this process waits for
    the worker and may compute only one chunk beyond the worker's, so the worker's chunks are
    certainly among them (by default this process computes them itself while the worker
    starts, which for 22 chunks may be all of them)."""
    import robust_dexterity.synthesis.scenarios as scenarios

    monkeypatch.setattr(scenarios, "SCENARIOS_PER_WORKER", 1)  # a worker even for 20 000
    if ahead is not None:
        monkeypatch.setattr(scenarios, "MAX_CHUNKS_AHEAD", ahead)
        monkeypatch.setattr(scenarios, "COMPUTE_WHILE_WORKERS_START", False)
    one = sample_scenarios("xi", 20_000, seed=4, lean=lean)
    two = sample_scenarios("xi", 20_000, seed=4, lean=lean, workers=2)
    fields = ("A", "B") if lean else ("A", "B", "V", "q", "x_o", "delta", "tau", "normal_force")
    for name in fields:
        assert np.array_equal(getattr(one, name), getattr(two, name)), name
    assert one.acceptance_rate == two.acceptance_rate
    with pytest.raises(ValueError, match="workers=0 must be a positive integer"):
        sample_scenarios("xi", 10, workers=0)
