"""The real-arm benchmark runs and prints its numbers (timed, so excluded by default)."""

import pytest
from robust_dexterity.sims.bench import robot as bench_robot
from robust_dexterity.sims.bench.robot import del_prete_bounds
from robust_dexterity.synthesis.viability import JointLimits, acceleration_bounds


def test_del_prete_scalar_reimplementation_matches_the_nominal_library_bounds():
    # The comparison is only fair if the scalar code computes the same bounds (w = 0).
    import numpy as np

    limits = JointLimits([-2.0, -1.0], [2.0, 1.5], [5.0, 2.0], [10.0, 8.0])
    rng = np.random.default_rng(3)
    for _ in range(300):
        q = rng.uniform(limits.q_min, limits.q_max)
        v = rng.uniform(-limits.v_max, limits.v_max)
        lb, ub = acceleration_bounds(q, v, limits, 0.05, 0.0, "viability")
        slb, sub = del_prete_bounds(*[x.tolist() for x in (q, v, *vars(limits).values())], 0.05)
        np.testing.assert_allclose(slb, lb, atol=1e-6)
        np.testing.assert_allclose(sub, ub, atol=1e-6)


@pytest.mark.bench
def test_bench_robot_prints_its_numbers(capsys):
    results = bench_robot.run(quick=True)
    bench_robot.print_report(results)
    assert "Del Prete-style scalar" in capsys.readouterr().out
