"""The plant interface: the :class:`Plant` protocol, its output names and the discrete state-space type."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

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



@runtime_checkable
class Plant(Protocol):
    """What the rest of flexid asks of a plant (the FD beam, :class:`flexid.plant.beam.FDModel`, is one).

    A plant is a discrete LTI system at its own step ``time_step`` driven by the hub torque
    (N m, held over each step) with the outputs named in :data:`OUTPUTS`. The controller's
    zero-order hold at a multiple of ``time_step`` is formed from :meth:`state_space` by
    :func:`flexid.control.lti.zoh_discretise`, so a new plant needs only these members.
    """

    time_step: float

    @property
    def natural_frequencies_hz(self) -> np.ndarray:
        """Flexible-mode frequencies, Hz, ascending (the rigid-body mode excluded)."""

    def simulate(self, torque: np.ndarray):
        """Response from rest to a torque record: an object with one array attribute per :data:`OUTPUTS` name."""

    def state_space(self) -> DiscreteStateSpace:
        """The plant as ``x_{j+1} = A x_j + B τ_j``, ``outputs_j = C x_j`` at ``time_step``."""
