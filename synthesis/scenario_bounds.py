"""Sample sizes and risk levels of the scenario approach (paper Theorems 1-2; Campi & Garatti 2018).

Everything is computed in log space, so the answers stay exact (to floating point) for N up to 1e8.

* ``sample_size(eps, beta, d)``: eq. (25), the smallest N with
  ``sum_{i=0}^{d-1} C(N, i) eps^i (1 - eps)^(N - i) <= beta`` (Campi & Garatti 2008, Calafiore & Campi 2006).
* ``sample_size_optimality(eps, beta, L, n_xi, d)``: Theorem 2 / eq. (29), ``N((eps / L)^n_xi, beta)``,
  with the constraint margin ``margin(eps, L, n_xi) = L eps^(1 / n_xi)`` (the paper calls it alpha).
* ``wait_and_judge_epsilon(N, k, beta)``: the a posteriori risk of Campi & Garatti, "Wait-and-judge
  scenario optimization", Math. Program. 167 (2018), Theorem 1: ``eps(k) = 1 - t(k)`` with t(k) the unique
  root in (0, 1) of ``C(N, k) t^(N - k) = beta / (N + 1) * sum_{i=k}^{N} C(i, k) t^(i - k)``.
"""

from __future__ import annotations

import math

import numpy as np
from robust_dexterity.models.checks import check_count, check_positive, check_range
from scipy.optimize import brentq
from scipy.special import gammaln, logsumexp
from scipy.stats import beta as beta_dist
from scipy.stats import binom

MAX_SAMPLES = 10**8


def log_binomial_tail(N: int, d: int, epsilon: float) -> float:
    """log sum_{i=0}^{d-1} C(N, i) eps^i (1 - eps)^(N - i): the log probability that fewer than d of
    N independent events of probability eps happen (the left side of (25))."""
    if d <= 0:
        return -math.inf
    i = np.arange(min(d, N + 1))
    log_terms = (
        gammaln(N + 1)
        - gammaln(i + 1)
        - gammaln(N - i + 1)
        + i * math.log(epsilon)
        + (N - i) * math.log1p(-epsilon)
    )
    return float(logsumexp(log_terms))


def sample_size(epsilon: float, beta: float, n_decision: int) -> int:
    """Eq. (25): the smallest N whose binomial tail is <= beta, found by doubling then bisection.

    Raises ValueError when the answer exceeds 1e8 (the range this function is validated for).
    """
    check_range("epsilon", epsilon, 0.0, 1.0, open_low=True, open_high=True)
    check_range("beta", beta, 0.0, 1.0, open_low=True)
    check_count("n_decision", n_decision, 1)
    log_beta = math.log(beta)

    def holds(N: int) -> bool:
        return log_binomial_tail(N, n_decision, epsilon) <= log_beta

    lo, hi = n_decision - 1, n_decision  # the tail is 1 for N < d, so N >= d
    while not holds(hi):
        lo, hi = hi, 2 * hi
        if lo > MAX_SAMPLES:
            raise ValueError(
                f"sample_size(epsilon={epsilon}, beta={beta}, n_decision={n_decision}) exceeds "
                f"{MAX_SAMPLES:.0e}; increase epsilon or beta"
            )
    while hi - lo > 1:  # holds(hi), not holds(lo); the tail decreases in N
        mid = (lo + hi) // 2
        if holds(mid):
            hi = mid
        else:
            lo = mid
    if hi > MAX_SAMPLES:
        raise ValueError(f"sample size {hi} exceeds {MAX_SAMPLES:.0e}")
    return hi


def optimality_level(epsilon: float, lipschitz: float, n_xi: int) -> float:
    """The violation level (eps / L)^n_xi at which Theorem 2 evaluates N(., beta)."""
    check_positive("epsilon", epsilon)
    check_positive("lipschitz", lipschitz)
    check_count("n_xi", n_xi, 1)
    level = (epsilon / lipschitz) ** n_xi
    if not 0 < level < 1:
        raise ValueError(
            f"(epsilon / L)^n_xi = ({epsilon} / {lipschitz})^{n_xi} = {level:.4g} must lie in (0, 1); "
            "Theorem 2 needs epsilon < L"
        )
    return level


def sample_size_optimality(
    epsilon: float, beta: float, lipschitz: float, n_xi: int, n_decision: int
) -> int:
    """Theorem 2, eq. (29): N >= N((eps / L)^n_xi, beta) with N(., .) of eq. (25)."""
    return sample_size(optimality_level(epsilon, lipschitz, n_xi), beta, n_decision)


def margin(epsilon: float, lipschitz: float, n_xi: int) -> float:
    """Theorem 2's constraint margin L eps^(1/n_xi) of (28) (printed as alpha in the paper)."""
    check_range("epsilon", epsilon, 0.0, 1.0)
    check_positive("lipschitz", lipschitz)
    check_count("n_xi", n_xi, 1)
    return lipschitz * epsilon ** (1.0 / n_xi)


def _wait_and_judge_gap(s: float, N: int, k: int, log_beta: float) -> float:
    """log(C(N,k) t^(N-k)) - log(beta/(N+1) sum_{i=k}^N C(i,k) t^(i-k)) at t = 1 - s.

    The sum is sum_{i=k}^N C(i,k) t^(i-k) = P[Binomial(N+1, s) >= k+1] / s^(k+1) (the (k+1)-th
    success of trials with success probability s = 1 - t happens by trial N+1), so each evaluation is
    O(1) instead of O(N). Increasing in t, i.e. decreasing in s.
    """
    log_t = math.log1p(-s)
    log_lhs = gammaln(N + 1) - gammaln(k + 1) - gammaln(N - k + 1) + (N - k) * log_t
    log_sum = binom.logsf(k, N + 1, s) - (k + 1) * math.log(s)
    return float(log_lhs - (log_beta - math.log(N + 1) + log_sum))


def wait_and_judge_epsilon(N: int, k: int, beta: float) -> float:
    """A posteriori risk eps(k) of Campi & Garatti (2018), Theorem 1, for k support scenarios out of N.

    With confidence 1 - beta the violation probability of the scenario solution is at most eps(k);
    eps(k) = 1 when k >= N. Root of the polynomial equation found by Brent's method on s = 1 - t in
    log space.
    """
    check_count("N", N, 1)
    check_count("k", k, 0)
    check_range("beta", beta, 0.0, 1.0, open_low=True, open_high=True)
    if k >= N:
        return 1.0
    log_beta = math.log(beta)
    lo, hi = 1e-300, 1.0 - 1e-16
    # gap(s -> 0) = log((k+1)/beta) > 0 and gap(s -> 1) -> -inf for k < N.
    if _wait_and_judge_gap(hi, N, k, log_beta) > 0:
        return 1.0
    return float(
        brentq(_wait_and_judge_gap, lo, hi, args=(N, k, log_beta), xtol=1e-300, rtol=1e-14)
    )


def clopper_pearson_upper(failures: int, trials: int, confidence: float = 0.99) -> float:
    """One-sided Clopper-Pearson upper bound on a probability from ``failures`` of ``trials``."""
    check_count("trials", trials, 1)
    check_count("failures", failures, 0)
    if failures > trials:
        raise ValueError(f"failures ({failures}) cannot exceed trials ({trials})")
    check_range("confidence", confidence, 0.0, 1.0, open_low=True, open_high=True)
    if failures == trials:
        return 1.0

    return float(beta_dist.ppf(confidence, failures + 1, trials - failures))
