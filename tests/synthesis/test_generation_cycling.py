"""Constraint generation on the hand's own scenarios, where the optimum's face is flat: it ends, and
with ``drop_near`` it drops inactive scenarios only near feasibility."""

import pytest
from robust_dexterity.synthesis.constraint_generation import (
    FASTER_SETTINGS,
    solve_constraint_generation,
)
from robust_dexterity.synthesis.controllers import (
    SynthesisConfig,
    balanced_scenarios,
    program_spec,
)
from robust_dexterity.synthesis.dregion import verify_solution
from robust_dexterity.synthesis.scenarios import sample_scenarios

CONFIG = SynthesisConfig()
DROP_NEAR = FASTER_SETTINGS["drop_near"]


@pytest.fixture(scope="module")
def hand_program():
    """N = 20 000 C^Xi_feas scenarios, posed as synthesize poses them."""
    spec = program_spec("feas", CONFIG)
    batch = sample_scenarios(
        "xi", 20_000, seed=CONFIG.seed, design_model=CONFIG.design_model, lean=True
    )
    _, A, B = balanced_scenarios("feas", batch, CONFIG)
    return A, B, spec


COMMON = dict(solver=CONFIG.solver, seed=CONFIG.seed, find_support=False, max_rounds=60)


def test_dropping_inactive_scenarios_does_not_cycle(hand_program):
    # With the defaults (10 initial scenarios, 10 per round, drops at any violation), the solver answered at the optimum with one of two points of the same gamma, each
    # violating a scenario the other needed, and generation dropped and re-added them until it
    # gave up after 500 rounds (max_violation alternating 1.67 and 0.86). A pair dropped once now
    # stays when it returns.
    A, B, spec = hand_program
    dropping = solve_constraint_generation(A, B, spec, **COMMON)
    keeping = solve_constraint_generation(A, B, spec, drop_inactive=None, **COMMON)
    assert dropping.rounds < 60
    assert dropping.certificate <= 1e-7
    verify_solution(A, B, dropping.solution, spec)
    assert dropping.solution.gamma == pytest.approx(keeping.solution.gamma, rel=1e-6)


def test_inactive_scenarios_leave_only_near_feasibility(hand_program):
    # The faster settings: far from feasibility (worst violation above drop_near |gamma|) no pair
    # leaves, and the optimum is the one of keeping every pair.
    A, B, spec = hand_program
    history = []
    near = solve_constraint_generation(
        A, B, spec, progress=history.append, **FASTER_SETTINGS, **COMMON
    )
    assert near.certificate <= 1e-7
    keeping = solve_constraint_generation(A, B, spec, drop_inactive=None, **COMMON)
    assert near.solution.gamma == pytest.approx(keeping.solution.gamma, rel=1e-6)
    far = [entry for entry in history if entry["max_violation"] > DROP_NEAR * abs(entry["gamma"])]
    close = [
        entry for entry in history if entry["max_violation"] <= DROP_NEAR * abs(entry["gamma"])
    ]
    assert far and close, "generation did not start far from feasibility: nothing to check"
    assert all(entry["dropped"] == 0 for entry in far)
    assert sum(entry["dropped"] for entry in close) > 0
