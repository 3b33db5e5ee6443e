"""Standard test functions with known minima, shared by the GA and PSO tests (vectorised: X is (P, D))."""

import numpy as np


def sphere(X):
    return ((X - 0.3) ** 2).sum(axis=1)  # minimum 0 at (0.3, 0.3, 0.3)


def rosenbrock(X):
    return (100.0 * (X[:, 1:] - X[:, :-1] ** 2) ** 2 + (1.0 - X[:, :-1]) ** 2).sum(axis=1)  # 0 at (1, 1, 1)


def rastrigin(X):
    return 10.0 * X.shape[1] + (X**2 - 10.0 * np.cos(2 * np.pi * X)).sum(axis=1)  # 0 at 0; local minima ≥ ~1

