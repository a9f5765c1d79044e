"""Sample sizes (25), (29), the wait-and-judge epsilon and Clopper-Pearson bounds."""

import itertools
import math

import mpmath
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from robust_dexterity.synthesis.scenario_bounds import (
    clopper_pearson_upper,
    log_binomial_tail,
    margin,
    sample_size,
    sample_size_optimality,
    wait_and_judge_epsilon,
)
from scipy.stats import binom


def test_paper_feasibility_setting_gives_110_not_the_printed_111():
    # Sec. IV-C: eps 0.5, beta 1e-3, 39 decision variables; the paper prints N = 111.
    assert sample_size(0.5, 1e-3, 39) == 110
    # Counting gamma as well (40 decision variables) gives 112.
    assert sample_size(0.5, 1e-3, 40) == 112


def test_sample_size_is_the_smallest_n_with_the_tail_below_beta():
    for eps, beta, d in [(0.5, 1e-3, 39), (0.1, 1e-6, 40), (0.01, 0.05, 5), (0.3, 0.5, 1)]:
        n = sample_size(eps, beta, d)
        assert binom.cdf(d - 1, n, eps) <= beta
        assert n == d or binom.cdf(d - 1, n - 1, eps) > beta


def test_theorem2_reading_nearest_to_the_paper():
    # The paper prints N = 111714; L = 8.0188, eps 0.99, beta 0.99, n_xi 4, d 39 gives 111724.
    assert sample_size_optimality(0.99, 0.99, 8.0188, 4, 39) == 111724
    # The literal beta = 0.999 gives 96875.
    assert sample_size_optimality(0.99, 0.999, 8.0188, 4, 39) == 96875
    assert margin(0.99, 8.0188, 4) == pytest.approx(8.0188 * 0.99**0.25)


def test_sample_size_valid_up_to_1e8():
    n = sample_size(1e-6, 1e-6, 40)
    assert 5e7 < n < 1e8
    assert log_binomial_tail(n, 40, 1e-6) <= math.log(1e-6) < log_binomial_tail(n - 1, 40, 1e-6)
    with pytest.raises(ValueError, match="exceeds"):
        sample_size(1e-7, 1e-9, 40)


@settings(max_examples=40, deadline=None)
@given(
    eps=st.floats(0.02, 0.9),
    beta=st.floats(1e-9, 0.5),
    d=st.integers(1, 60),
    factor=st.floats(0.3, 0.95),
)
def test_sample_size_monotone(eps, beta, d, factor):
    n = sample_size(eps, beta, d)
    assert sample_size(eps * factor, beta, d) >= n  # smaller level: more samples
    assert sample_size(eps, beta * factor, d) >= n  # more confidence: more samples
    assert sample_size(eps, beta, d + 1) >= n  # more decision variables: more samples


@pytest.mark.parametrize("bad", [0.0, 1.0, -0.1, float("nan")])
def test_bad_epsilon_is_an_error(bad):
    with pytest.raises(ValueError, match="epsilon"):
        sample_size(bad, 1e-3, 39)


def test_wait_and_judge_hand_checked():
    # N = 1, k = 0: beta/2 (1 + t) = t, so t = beta / (2 - beta); beta = 1/2 gives eps = 2/3.
    assert wait_and_judge_epsilon(1, 0, 0.5) == pytest.approx(2.0 / 3.0, rel=1e-12)
    # N = 2, k = 1: beta/3 (1 + 2t) = 2t, so t = beta / (6 - 2 beta); beta = 0.3 gives t = 0.3/5.4.
    assert wait_and_judge_epsilon(2, 1, 0.3) == pytest.approx(1 - 0.3 / 5.4, rel=1e-12)
    assert wait_and_judge_epsilon(5, 5, 0.1) == 1.0


def _wait_and_judge_reference(N, k, beta):
    """The polynomial of Campi & Garatti (2018), summed term by term in 50-digit arithmetic."""
    mpmath.mp.dps = 50

    def f(t):
        s = mpmath.fsum(mpmath.binomial(i, k) * t ** (i - k) for i in range(k, N + 1))
        return beta / mpmath.mpf(N + 1) * s - mpmath.binomial(N, k) * t ** (N - k)

    lo, hi = mpmath.mpf(0), mpmath.mpf(1)  # f(0) = beta / (N + 1) > 0 > f(1)
    for _ in range(120):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if f(mid) > 0 else (lo, mid)
    return 1 - float(lo)


@pytest.mark.parametrize(
    "N,k,beta", [(111, 0, 1e-3), (111, 5, 1e-3), (111, 39, 1e-3), (400, 12, 1e-6)]
)
def test_wait_and_judge_matches_the_polynomial(N, k, beta):
    assert wait_and_judge_epsilon(N, k, beta) == pytest.approx(
        _wait_and_judge_reference(N, k, beta), rel=1e-8
    )


def test_wait_and_judge_monotone_and_tighter_with_few_support_scenarios():
    values = [wait_and_judge_epsilon(10_000, k, 1e-6) for k in range(0, 41, 5)]
    assert all(a < b for a, b in itertools.pairwise(values))
    # Few support scenarios: far below the a priori level the same N guarantees for d = 40.
    n = sample_size(0.05, 1e-6, 40)
    assert wait_and_judge_epsilon(n, 3, 1e-6) < 0.5 * 0.05


def test_clopper_pearson():
    assert clopper_pearson_upper(0, 100_000, 0.99) == pytest.approx(1 - 0.01 ** (1 / 100_000))
    upper = clopper_pearson_upper(50, 1000, 0.99)
    assert 0.05 < upper < 0.08
    assert binom.cdf(50, 1000, upper) == pytest.approx(0.01, rel=1e-6)
