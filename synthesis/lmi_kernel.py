"""The scenario screen of :func:`synthesis.dregion.lmi_violations`, compiled.

A pass of constraint generation asks, for every scenario, whether each of its three D-region LMI
matrices has ``lambda_max(M_k) < s``, i.e. whether ``s I - M_k`` is positive definite; only the
scenarios that fail get exact eigenvalues. In numpy that screen is a batched LDL^T over arrays of
(n, n, chunk) values, several temporaries per scenario and per LMI; at 10^6 scenarios a pass took
about 5 s. Here it is one Numba loop over the scenarios with a few n x n work matrices reused:
``X = A P - B Y``, then a Cholesky factorization per LMI that stops at the first pivot <= 0.

The same tests as the numpy screen, decided the same way in exact arithmetic (a pivot compared
with 0): decay ``s I - 2 alpha P - (X + X^T)``; sector, Hermitian,
``s I - sin(theta) (X + X^T) + i cos(theta) (X - X^T)``; disk, by Schur's complement with the
common ``R = r P + s I = L L^T``: ``R - Z^T Z`` with ``Z = L^-1 X`` (when ``R`` is not positive
definite every disk matrix fails the screen and gets its eigenvalues). Rounding can only flip a
decision for matrices within rounding of singular, as in numpy's screen; a failed screen costs an
eigenvalue, never correctness, and a passed one is checked again by the certificate's tolerance.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit
from robust_dexterity.synthesis.cores import available_cores

# Below this many scenarios one thread screens them all (a thread's start costs more).
SCENARIOS_PER_THREAD = 50_000


@njit(inline="always")
def _cholesky_ok(S, n) -> bool:
    """Cholesky of the symmetric ``S`` in place (lower part); False at the first pivot <= 0."""
    for j in range(n):
        d = S[j, j]
        for k in range(j):
            d -= S[j, k] * S[j, k]
        if not d > 0.0:
            return False
        root = math.sqrt(d)
        S[j, j] = root
        for i in range(j + 1, n):
            x = S[i, j]
            for k in range(j):
                x -= S[i, k] * S[j, k]
            S[i, j] = x / root
    return True


@njit(inline="always")
def _hermitian_cholesky_ok(Hr, Hi, n) -> bool:
    """Cholesky of the Hermitian ``Hr + i Hi`` in place (lower part, real and imaginary arrays)."""
    for j in range(n):
        d = Hr[j, j]
        for k in range(j):
            d -= Hr[j, k] * Hr[j, k] + Hi[j, k] * Hi[j, k]
        if not d > 0.0:
            return False
        root = math.sqrt(d)
        Hr[j, j] = root
        Hi[j, j] = 0.0
        for i in range(j + 1, n):
            # (H[i, j] - sum_k L[i, k] conj(L[j, k])) / L[j, j]
            xr, xi = Hr[i, j], Hi[i, j]
            for k in range(j):
                xr -= Hr[i, k] * Hr[j, k] + Hi[i, k] * Hi[j, k]
                xi -= Hi[i, k] * Hr[j, k] - Hr[i, k] * Hi[j, k]
            Hr[i, j] = xr / root
            Hi[i, j] = xi / root
    return True


@njit(cache=True, nogil=True)
def screen_failures(
    A, B, P, Y, decay_shift, s, sin_theta, cos_theta, R, l_inv, schur, r, fail, proxy
):
    """``fail[k, j]`` (N, 3 bools): scenario k's LMI j (decay, disk, sector) is not proven to have
    ``lambda_max < s`` and needs its eigenvalues. Where it fails, ``proxy[k, j]`` is a lower bound
    of that ``lambda_max`` from Rayleigh quotients of unit vectors (the ranking when not every
    failure gets eigenvalues): decay, the largest diagonal entry of ``X + X^T + 2 alpha P``; disk,
    ``max X_ij - r (P_ii + P_jj) / 2`` from ``v = (e_i + e_j') / sqrt(2)``; sector, the largest
    diagonal entry of ``sin(theta) (X + X^T)``."""
    N, n, m = A.shape[0], A.shape[1], B.shape[2]
    X = np.empty((n, n))
    S = np.empty((n, n))
    Hi = np.empty((n, n))
    for c in range(N):
        for i in range(n):
            for j in range(n):
                x = 0.0
                for k in range(n):
                    x += A[c, i, k] * P[k, j]
                for k in range(m):
                    x -= B[c, i, k] * Y[k, j]
                X[i, j] = x
        # decay: s I - 2 alpha P - (X + X^T)
        for i in range(n):
            for j in range(i + 1):
                S[i, j] = decay_shift[i, j] - (X[i, j] + X[j, i])
        fail[c, 0] = not _cholesky_ok(S, n)
        if fail[c, 0]:
            best = -math.inf
            for i in range(n):
                best = max(best, 2.0 * X[i, i] + (s - decay_shift[i, i]))
            proxy[c, 0] = best
        # sector: s I - sin (X + X^T) + i cos (X - X^T), lower part
        for i in range(n):
            for j in range(i + 1):
                S[i, j] = -sin_theta * (X[i, j] + X[j, i])
                Hi[i, j] = cos_theta * (X[i, j] - X[j, i])
            S[i, i] += s
        fail[c, 2] = not _hermitian_cholesky_ok(S, Hi, n)
        if fail[c, 2]:
            best = -math.inf
            for i in range(n):
                best = max(best, 2.0 * sin_theta * X[i, i])
            proxy[c, 2] = best
        # disk: R - Z^T Z with Z = L^-1 X (l_inv lower triangular)
        if schur:
            for i in range(n):
                for j in range(n):
                    z = 0.0
                    for k in range(i + 1):
                        z += l_inv[i, k] * X[k, j]
                    Hi[i, j] = z  # Hi holds Z here
            for i in range(n):
                for j in range(i + 1):
                    g = R[i, j]
                    for k in range(n):
                        g -= Hi[k, i] * Hi[k, j]
                    S[i, j] = g
            fail[c, 1] = not _cholesky_ok(S, n)
        else:
            fail[c, 1] = True
        if fail[c, 1]:
            best = -math.inf
            for i in range(n):
                for j in range(n):
                    best = max(best, X[i, j] - 0.5 * r * (P[i, i] + P[j, j]))
            proxy[c, 1] = best


def screen(A, B, P, Y, decay_shift, s, sin_theta, cos_theta, R, l_inv, schur, r, threads=None):
    """:func:`screen_failures` over all scenarios, split into contiguous blocks screened in
    parallel threads (the kernel releases the GIL). ``threads`` None: up to one per available
    core, with at least ``SCENARIOS_PER_THREAD`` scenarios each. Returns ``(fail, proxy)``; ``proxy``
    is defined where ``fail`` is True. The result does not depend on the threads."""
    N = A.shape[0]
    fail = np.empty((N, 3), dtype=bool)
    proxy = np.empty((N, 3))
    if threads is None:
        threads = min(available_cores(), N // SCENARIOS_PER_THREAD)
    threads = max(1, min(int(threads), N))
    bounds = np.linspace(0, N, threads + 1).astype(np.int64)

    def block(k):
        lo, hi = bounds[k], bounds[k + 1]
        screen_failures(
            A[lo:hi], B[lo:hi], P, Y, decay_shift, s, sin_theta, cos_theta, R, l_inv, schur, r,
            fail[lo:hi], proxy[lo:hi],
        )  # fmt: skip

    if threads == 1:
        block(0)
    else:
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(block, range(threads)))
    return fail, proxy
