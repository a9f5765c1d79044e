"""Shared pytest configuration: headless plotting and no model downloads."""

import os
import signal

os.environ.setdefault("MPLBACKEND", "Agg")
# A suite started in the background by a non-interactive shell inherits SIGINT ignored, and so
# would every command the Ctrl-C tests start (they would then never see their Ctrl-C): give the
# suite Python's own handler, so the commands start as they do from a terminal.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
# Meshcat stays available; any other network access by Drake (model downloads) is refused.
os.environ.setdefault("DRAKE_ALLOW_NETWORK", "meshcat")

import pytest
from hypothesis import settings
from robust_dexterity.synthesis.benchmark_systems import spring_damper_batch
from robust_dexterity.synthesis.controllers import ControllerGains
from robust_dexterity.synthesis.dregion import ProgramSpec, solve_region_program

# Under CI the property tests draw the same examples every run (a failure there is reproducible
# and not a roll of the dice); locally they keep exploring new ones.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture(scope="module")
def fixture_gains():
    """A small solved region program packed as controller gains, with its (A, B) batch."""
    A, B = spring_damper_batch(20, seed=4)
    sol = solve_region_program(A, B, ProgramSpec())
    meta = {
        "spec_hash": "abc123",
        "N": 20,
        "support_count": 3,
        "epsilon_a_priori": 0.5,
        "epsilon_a_posteriori": 0.4,
        "beta": 1e-3,
        "solver": "clarabel",
        "seed": 4,
    }
    return ControllerGains("feas", sol.gain, sol.P, sol.Y, sol.gamma, meta), (A, B)
