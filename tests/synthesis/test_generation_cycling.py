"""Constraint generation on the hand's own scenarios ends where the optimum's face is flat."""

import pytest
from robust_dexterity.synthesis.constraint_generation import solve_constraint_generation
from robust_dexterity.synthesis.controllers import (
    SynthesisConfig,
    balanced_scenarios,
    program_spec,
)
from robust_dexterity.synthesis.dregion import verify_solution
from robust_dexterity.synthesis.scenarios import sample_scenarios


def test_dropping_inactive_scenarios_does_not_cycle():
    # N = 20 000 C^Xi_feas scenarios, posed as synthesize poses them: at the optimum the solver
    # answered with one of two points of the same gamma, each violating a scenario the other
    # needed, and generation dropped and re-added them until it gave up after 500 rounds
    # (max_violation alternating 1.67 and 0.86). A pair dropped once now stays when it returns.
    config = SynthesisConfig()
    spec = program_spec("feas", config)
    batch = sample_scenarios(
        "xi", 20_000, seed=config.seed, design_model=config.design_model, lean=True
    )
    _, A, B = balanced_scenarios("feas", batch, config)
    common = dict(solver=config.solver, seed=config.seed, find_support=False, max_rounds=60)
    dropping = solve_constraint_generation(A, B, spec, **common)
    keeping = solve_constraint_generation(A, B, spec, drop_inactive=None, **common)
    assert dropping.rounds < 60
    assert dropping.certificate <= 1e-7
    verify_solution(A, B, dropping.solution, spec)
    assert dropping.solution.gamma == pytest.approx(keeping.solution.gamma, rel=1e-6)
