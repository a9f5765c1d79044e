"""The torque-limited pendulum of thesis Sec. 3.3.3-3.4: exact kernel, extended Bravo boxes,
the certified inner kernel, and Gilbert-Tan's LP set for the linear joint."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from robust_dexterity.synthesis import kernels as K
from robust_dexterity.synthesis.intervals import Interval
from scipy.integrate import solve_ivp

PRINTED = K.PendulumParameters(length=K.THESIS_LENGTH)
FITTED = K.PendulumParameters(length=K.FITTED_LENGTH)


@pytest.fixture(scope="module")
def exact_printed():
    return K.exact_kernel_boundary(PRINTED)


@pytest.fixture(scope="module")
def exact_fitted():
    return K.exact_kernel_boundary(FITTED)


@pytest.fixture(scope="module")
def fitted_dynamics():
    return K.pendulum_dynamics(FITTED)


def _inside_closed_form(params, boxes) -> bool:
    return all(
        b.v_max <= min(params.v_max, float(K.energy_boundary(params, b.q_max))) for b in boxes
    )


def test_exact_kernel_matches_energy_closed_form(exact_printed, exact_fitted):
    assert exact_printed.closed_form_error < 1e-6
    assert exact_fitted.closed_form_error < 1e-6
    # l = 1.5 m as printed: braking from q = 0 could stop from 2.459 rad/s, so v_max = 2 binds
    assert exact_printed.boundary_upper[0] == pytest.approx(2.4588, abs=1e-4)
    assert exact_printed.v_upper[0] == 2.0
    # l = 2.0 m gives the thesis' "ground truth" 1.92 (exactly 1.9238)
    assert exact_fitted.v_upper[0] == pytest.approx(1.9238, abs=1e-4)


def test_gravity_convention_helps_braking(fitted_dynamics):
    """q from the downward vertical: h(q) = m g l sin(q), the thesis' (3.14)."""
    q = np.array([[0.3]])
    h = fitted_dynamics.bias(q, np.zeros_like(q))[0, 0]
    assert h == pytest.approx(FITTED.gravity_torque * math.sin(0.3), rel=1e-12)


def test_too_weak_motor_is_rejected():
    with pytest.raises(ValueError, match="cannot hold the pendulum"):
        K.PendulumParameters(length=2.0, torque_limit=10.0)


@pytest.mark.parametrize(
    ("fraction", "boxes", "gap_percent"),
    # measured here (l = 2.0 m); the thesis reports 22 and 77 boxes and, against the exact
    # 1.9238 rad/s, 5.9 % (1/200, its 5.7 % against 1.92)
    [(1 / 50, 79, 5.57), (1 / 200, 366, 2.46)],
)
def test_extended_bravo_reproduction(exact_fitted, fitted_dynamics, fraction, boxes, gap_percent):
    result = K.extended_bravo(FITTED, fraction, dynamics=fitted_dynamics)
    assert len(result.boxes) == pytest.approx(boxes, rel=0.15)
    gap = K.worst_case_gap(exact_fitted, result.coverage)
    assert gap["gap_at_q_min_percent"] == pytest.approx(gap_percent, abs=0.5)
    # an inner approximation: every box below the exact boundary (closed form, no interpolation)
    assert _inside_closed_form(FITTED, result.boxes)


def test_bravo_threshold_refines_monotonically(exact_fitted, fitted_dynamics):
    coarse = K.extended_bravo(FITTED, 1 / 50, dynamics=fitted_dynamics)
    fine = K.extended_bravo(FITTED, 1 / 200, dynamics=fitted_dynamics)
    assert len(fine.boxes) > len(coarse.boxes)
    assert fine.coverage([0.0])[0] > coarse.coverage([0.0])[0]


def test_alg9_extension_reduces_the_accuracy_drift(exact_fitted, fitted_dynamics):
    plain = K.extended_bravo(FITTED, 1 / 200, extend_targets=False, dynamics=fitted_dynamics)
    extended = K.extended_bravo(FITTED, 1 / 200, dynamics=fitted_dynamics)
    # without Alg. 9 every region containing q = 0 brakes with the weakest deceleration:
    # v(0) = sqrt(2 * 2.5 * 0.5) = 1.58 at best
    assert plain.coverage([0.0])[0] < 1.59
    assert extended.coverage([0.0])[0] > 1.85
    assert _inside_closed_form(FITTED, plain.boxes)


def test_printed_alg6_curve_leaves_the_kernel(fitted_dynamics):
    """Alg. 6 as printed, sqrt(2 a (q_max - q)) + v_min, overestimates the braking curve."""
    result = K.extended_bravo(
        FITTED, 1 / 50, printed_curve=True, extend_targets=False, dynamics=fitted_dynamics
    )
    assert not _inside_closed_form(FITTED, result.boxes)


def test_bravo_rejects_bad_threshold():
    with pytest.raises(ValueError, match="threshold_fraction"):
        K.extended_bravo(FITTED, 1.5)


@pytest.mark.slow
def test_extended_bravo_finest_threshold(exact_fitted, fitted_dynamics):
    result = K.extended_bravo(FITTED, 1 / 2000, dynamics=fitted_dynamics)
    assert len(result.boxes) == pytest.approx(4244, rel=0.15)
    gap = K.worst_case_gap(exact_fitted, result.coverage)
    assert gap["gap_at_q_min_percent"] == pytest.approx(0.53, abs=0.3)
    assert _inside_closed_form(FITTED, result.boxes)


@pytest.mark.parametrize("params", [PRINTED, FITTED], ids=["l=1.5", "l=2.0"])
def test_certified_kernel_gap_below_a_tenth_of_a_percent(params):
    exact = K.exact_kernel_boundary(params, num_points=2001)
    certified = K.certified_pendulum_kernel(params)
    gap = K.worst_case_gap(exact, certified.upper)
    assert gap["worst_gap_percent"] < 0.1
    assert gap["inside_exact"]
    q = np.linspace(params.q_min, params.q_max, 5001)
    assert np.all(
        certified.upper(q) <= np.minimum(K.energy_boundary(params, q), params.v_max) + 1e-12
    )
    assert K.verify_certified_kernel_mpmath(certified)


def test_certificate_holds_at_sampled_positions():
    """The true braking deceleration is at least the cell's bound at 20000 random positions."""
    certified = K.certified_pendulum_kernel(FITTED)
    rng = np.random.default_rng(0)
    q = rng.uniform(FITTED.q_min, FITTED.q_max, 20000)
    k = np.clip(np.searchsorted(certified.edges, q, side="right") - 1, 0, certified.decel.size - 1)
    true_decel = (FITTED.torque_limit + FITTED.gravity_torque * np.sin(q)) / FITTED.inertia
    assert np.all(true_decel >= certified.decel[k])


@settings(max_examples=25, deadline=None)
@given(st.floats(0.0, 0.49), st.floats(0.9, 1.0))
def test_certified_set_is_invariant_under_full_braking(q0, depth):
    """From states on (or just under) the certified boundary, braking with the saturated torque
    keeps the state inside the certified set until it stops, then it can hold."""
    certified = K.certified_pendulum_kernel(FITTED, num_cells=400)
    v0 = depth * float(certified.upper(q0))

    def braking(_t, x):
        return [
            x[1],
            (-FITTED.torque_limit - FITTED.gravity_torque * math.sin(x[0])) / FITTED.inertia,
        ]

    def stopped(_t, x):
        return x[1]

    stopped.terminal = True
    sol = solve_ivp(
        braking, (0.0, 5.0), [q0, v0], events=stopped, rtol=1e-11, atol=1e-12, max_step=0.005
    )
    q, v = sol.y
    assert np.all(v <= certified.upper(q) + 1e-7)
    assert q[-1] <= FITTED.q_max + 1e-9
    assert certified.hold_torque_margin > 0.0


def test_gilbert_tan_converges_to_the_chapter_2_kernel():
    result = K.gilbert_tan_kernel(num_points=21)
    assert 5 <= result.horizon <= 30
    q = result.q[result.q < 2.0]
    continuous = np.minimum(np.sqrt(2.0 * 10.0 * (2.0 - q)), 5.0)
    relative = np.abs(result.v_max_viable[result.q < 2.0] - continuous) / continuous
    assert np.max(relative) < 0.1
    assert np.all(result.v_max_viable <= 5.0 + 1e-9)


def test_interval_bounds_on_a_box_are_inner():
    dynamics = K.pendulum_dynamics(FITTED)
    from robust_dexterity.synthesis.intervals import inner_acceleration_bounds_1dof

    low, high = inner_acceleration_bounds_1dof(
        dynamics, Interval([[0.1]], [[0.3]]), Interval([[0.0]], [[2.0]])
    )
    q = np.linspace(0.1, 0.3, 101)
    assert np.all(low[0] >= (-15.0 - FITTED.gravity_torque * np.sin(q)) / FITTED.inertia - 1e-12)
    assert np.all(high[0] <= (15.0 - FITTED.gravity_torque * np.sin(q)) / FITTED.inertia + 1e-12)


def test_cli_pendulum_json(tmp_path, capsys):
    from robust_dexterity.sims.cli import main

    assert (
        main(
            [
                "kernel",
                "pendulum",
                "--length",
                "2.0",
                "--method",
                "certified",
                "--out",
                str(tmp_path),
                "--json",
            ]
        )
        == 0
    )
    report = json.loads(capsys.readouterr().out)
    assert report["v_max_viable_at_q0_exact"] == pytest.approx(1.9238, abs=1e-4)
    assert report["worst_gap_percent"] < 0.1
    assert report["box_count"] == 1000
    assert report["certified"]["mpmath_verified"] is True
    assert (tmp_path / "kernels" / "kernel_pendulum_l2_certified.png").stat().st_size > 10_000


def test_cli_pendulum_bravo_figure(tmp_path, capsys):
    from robust_dexterity.sims.cli import main

    assert (
        main(
            [
                "kernel",
                "pendulum",
                "--method",
                "bravo",
                "--threshold",
                "1/50",
                "--out",
                str(tmp_path),
                "--json",
            ]
        )
        == 0
    )
    report = json.loads(capsys.readouterr().out)
    assert report["v_max_viable_at_q0_exact"] == 2.0  # l = 1.5 m: the velocity bound binds
    assert report["bravo"][0]["inside_exact"] is True
    assert (tmp_path / "kernels" / "kernel_pendulum_l1.5_bravo_50.png").is_file()


def test_cli_rejects_bad_threshold(capsys):
    from robust_dexterity.sims.cli import main

    with pytest.raises(SystemExit):
        main(["kernel", "pendulum", "--threshold", "2"])
    assert "must be in (0, 1)" in capsys.readouterr().err


@pytest.mark.parametrize("params", [PRINTED, FITTED], ids=["l=1.5", "l=2.0"])
def test_pendulum_invariant_set_under_the_torque_aware_filter(params):
    """Chapter 2's kernel with interval-certified authority, simulated in Drake from its boundary
    with a reckless command, saturated torques and a worst-sign torque disturbance: kept, and the
    saturation never acts. Symmetric authority (eq. 3.12) is very conservative (near q_max
    gravity leaves little torque to accelerate upward); the asymmetric one is not."""
    from robust_dexterity.sims.kernels.study import pendulum_invariant_report

    exact = K.exact_kernel_boundary(params)
    report = pendulum_invariant_report(params, K.pendulum_dynamics(params), exact, duration=1.5)
    measured = {  # (gap at q = 0, worst gap over q) in percent, as measured here
        K.THESIS_LENGTH: {
            "symmetric": (43.4, 58.9),
            "asymmetric": (0.0, 23.7),
            "position_dependent": (0.0, 7.8),
        },
        K.FITTED_LENGTH: {
            "symmetric": (81.2, 83.6),
            "asymmetric": (18.1, 28.5),
            "position_dependent": (18.1, 18.3),
        },
    }[params.length]
    assert set(report) == set(measured)
    for name, entry in report.items():
        assert entry.discrete_time_condition
        assert entry.simulation_max_limit_violation == 0.0
        assert not entry.simulation_left_set
        assert not entry.simulation_saturation_acted
        assert entry.gap_at_q0_percent == pytest.approx(measured[name][0], abs=1.0)
        assert entry.worst_gap_percent == pytest.approx(measured[name][1], abs=1.0)


@pytest.mark.parametrize("position_cells", [None, 50], ids=["asymmetric", "position-dependent"])
@pytest.mark.parametrize("params", [PRINTED, FITTED], ids=["l=1.5", "l=2.0"])
def test_asymmetric_bounds_never_conflict_on_the_set(params, position_cells):
    """On a 201 x 401 grid of the state box, at every state of the asymmetric set the filter's
    bounds are consistent (lb <= ub), and the brake of each side is within the certified torques."""
    certified = K.certify_invariant_set(
        K.pendulum_dynamics(params),
        params.q_min,
        params.q_max,
        params.v_max,
        1e-3,
        0.05,
        asymmetric=True,
        position_cells=position_cells,
    )
    assert certified.asymmetric and certified.condition_satisfied
    grid_q, grid_v = np.meshgrid(
        np.linspace(params.q_min, params.q_max, 201), np.linspace(-2.0, 2.0, 401), indexing="ij"
    )
    q, v = grid_q.reshape(-1, 1), grid_v.reshape(-1, 1)
    inside = certified.contains(q, v)
    assert inside.sum() > 10_000
    lb, ub = K.torque_aware_bounds(certified, q[inside], v[inside])
    assert np.all(lb <= ub)
    assert np.all(lb >= -certified.accel_down) and np.all(ub <= certified.accel_up)
    # torque check: (tau_min - h)/M <= lb and ub <= (tau_max - h)/M at every grid state
    g = params.gravity_torque * np.sin(q[inside])
    assert np.all(lb >= (-params.torque_limit - g) / params.inertia - 1e-12)
    assert np.all(ub <= (params.torque_limit - g) / params.inertia + 1e-12)


def test_typed_results_have_the_json_of_the_old_reports():
    """to_jsonable of the typed results has the keys, in order, of the report dicts of before;
    the optional entries (a method not run, a figure without an output folder) are absent."""
    from robust_dexterity.sims.common import to_jsonable
    from robust_dexterity.sims.kernels.study import gilbert_tan_report, pendulum_report

    report = pendulum_report(2.0, "bravo", 1 / 50, None)
    payload = to_jsonable(report)
    assert list(payload) == [
        "length_m", "mass_kg", "torque_limit_Nm", "q_range_rad", "v_range_rad_s", "exact",
        "bravo", "v_max_viable_at_q0_exact", "v_max_viable_at_q0_approx", "worst_gap_percent",
        "box_count", "seconds",
    ]  # fmt: skip
    assert list(payload["exact"]) == [
        "v_max_viable_at_q0", "braking_boundary_at_q0_uncapped", "closed_form_v_at_q0",
        "integration_vs_closed_form_max_error", "seconds",
    ]  # fmt: skip
    assert list(payload["bravo"][0]) == [
        "threshold_fraction", "boxes", "thesis_boxes", "v_at_q0_exact", "v_at_q0_approx",
        "gap_at_q0_percent", "thesis_v_at_q0", "inside_exact", "seconds",
    ]  # fmt: skip
    # The summary of before: the last Bravo run's values.
    assert payload["worst_gap_percent"] == report.bravo[-1].gap_at_q0_percent
    assert payload["box_count"] == report.bravo[-1].boxes
    gilbert = to_jsonable(gilbert_tan_report(None))
    assert list(gilbert) == [
        "limits_q_v_a", "dt_s", "horizon_t_star", "linear_programs", "seconds",
        "closed_form_seconds", "max_relative_shortfall_vs_continuous_kernel_percent",
        "max_relative_excess_vs_continuous_kernel_percent",
    ]  # fmt: skip
