"""What the loops take of a plant: its output names and the discrete state-space type."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: names of the outputs of :meth:`FDModel.simulate` and rows of :attr:`DiscreteStateSpace.C`
OUTPUTS = ("hub_angle", "tip_displacement", "tip_deflection")


@dataclass(frozen=True)
class DiscreteStateSpace:
    """The FD scheme as a discrete LTI system at Δt: ``x_{j+1} = A x_j + B τ_j``, ``outputs_j = C x_j``.

    State ordering of :meth:`FDModel.state_space` ``("physical")``, length 2(n+1): ``x_j = [q_j, q_j − q_{j−1}]`` with ``q = [θ, y_1, ..., y_n]``
    (rad, m, ..., m), i.e. ``x[0] = θ_j``, ``x[i] = y_i`` at step j (i = 1..n, y_i at x = iΔx),
    ``x[n+1] = θ_j − θ_{j−1}``, ``x[n+1+i] = y_i(j) − y_i(j−1)``; the second half divided by Δt is the
    backward-difference velocity. Rest is ``x = 0``. Rows of C are :attr:`outputs`; the input is the
    hub torque τ_j, N m, held over step j. A zero-order hold over k FD steps is
    ``x_{j+k} = A^k x_j + (Σ_{i<k} A^i) B τ``.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    dt: float
    outputs: tuple[str, ...] = OUTPUTS
