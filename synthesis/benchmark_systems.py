"""A hand-independent scenario family for tests and benchmarks of the LMI machinery: perturbed 3-DOF
mass-spring-dampers (6 states, 3 inputs, like the object-level hand model).

x = (q, q'), x' = [[0, I], [-M^-1 K, -M^-1 D]] x + [[0], [M^-1]] u, with masses, stiffnesses and dampings
drawn uniformly around nominal values (fixed seed), so a test never depends on the hand model.
"""

from __future__ import annotations

import numpy as np


def spring_damper_batch(
    n: int, seed: int = 0, spread: float = 0.3
) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    k = 3
    mass = 1.0 + spread * rng.uniform(-1, 1, (n, k))
    stiff = 2.0 + 2.0 * spread * rng.uniform(-1, 1, (n, k))
    damp = 0.3 + 0.3 * spread * rng.uniform(-1, 1, (n, k))
    coupling = 0.5 * spread * rng.uniform(-1, 1, (n, 1))
    K = stiff[:, :, None] * np.eye(k) + coupling[:, :, None] * (np.ones((k, k)) - np.eye(k))
    D = damp[:, :, None] * np.eye(k)
    minv = (1.0 / mass)[:, :, None] * np.eye(k)
    # An input direction that mixes the coordinates, as a grasp map does.
    mix = np.array([[1.0, 0.2, 0.0], [0.0, 1.0, 0.3], [0.1, 0.0, 1.0]])
    A = np.zeros((n, 2 * k, 2 * k))
    A[:, :k, k:] = np.eye(k)
    A[:, k:, :k] = -minv @ K
    A[:, k:, k:] = -minv @ D
    B = np.zeros((n, 2 * k, k))
    B[:, k:, :] = minv @ mix
    return A, B
