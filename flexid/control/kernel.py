"""The compiled per-sample closed-loop kernel of :class:`flexid.control.robust.RobustCost`.

One call simulates every scenario row (candidate × scenario) of one plant for ``K`` samples and
returns the sums and extremes the costs and constraints need (no (rows, K) record unless asked).
The arithmetic is the per-sample recursion of ``RobustCost`` (``docs/tuning.md``) in the same
order; only the plant step changes form:

* ``block`` plants (:class:`flexid.control.modal.ModalPlant`): 2×2 diagonal blocks (O(n) per
  step) and a dense remainder;
* ``arx`` plants: the ARX difference equation on circular histories of y and v (the regressor
  coordinates' step without the shift), O(na + nb).

Rows are the inner, contiguous axis of every state array, so each operation is one loop over
rows that the compiler vectorises without reassociating any sum (no fastmath: the results do not
depend on the vector width). numba is imported on first use only (the tuning path), and its
compile cache lives in ``$NUMBA_CACHE_DIR``, by default ``~/.cache/flexid/numba``, outside the
source tree.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: per-row outputs of a kernel call, in this order
FIELDS = ("sq", "ab", "kab", "max_s", "e0", "e1", "end_err", "max_u")


@dataclass(frozen=True)
class LoopRows:
    """The controller of every scenario row and its inputs.

    Attributes
    ----------
    dr, dy, kiT, k2 : ndarray (rows,)
        ``u = ξ − k2 η + dr r − dy y_f``, ``ξ⁺ = ξ + kiT (r − y_f)`` (shift-operator PID of
        :meth:`flexid.control.pid.PIDStructure.matrices`).
    cr, pole : float
        ``η⁺ = pole η + cr r − y_f``.
    notch : ndarray (5,)
        ``[a11, a12, c1, c2, dn]`` of the notch on the measurement (``dn = 0`` and ``c = 0``:
        none, see ``has_notch``).
    has_notch : bool
    r, d : ndarray (S, K)
        The reference fed to the controller and the load at the plant input, per scenario (the rows are
        grouped by scenario, in S blocks of equal size).
    target : ndarray (S,)
        The error of a row is ``target − y`` (the step height; 0 for a load scenario).
    final : ndarray (rows,)
        Steady-state value for the overshoot and settling measures (``y/final``).
    band : float
        Settling band.
    """

    dr: np.ndarray
    dy: np.ndarray
    kiT: np.ndarray
    k2: np.ndarray
    cr: float
    pole: float
    notch: np.ndarray
    has_notch: bool
    r: np.ndarray
    d: np.ndarray
    target: np.ndarray
    final: np.ndarray
    band: float


def compiled():
    """The numba loops, :mod:`flexid.control.kernel_loops` (compiled or loaded from the cache on first use).

    Their cache is ``NUMBA_CACHE_DIR``, set to ``~/.cache/flexid/numba`` unless it is set (checked
    first: building the path on every kernel call cost ~0.1 ms, i.e. ~1.5 ms of a population's 15 calls).
    """
    if "NUMBA_CACHE_DIR" not in os.environ:
        os.environ["NUMBA_CACHE_DIR"] = str(Path.home() / ".cache" / "flexid" / "numba")
    from flexid.control import kernel_loops

    return kernel_loops


@dataclass(frozen=True)
class KernelPlant:
    """A plant in the form the kernel steps: ``kind`` ``"block"`` (``modal``) or ``"arx"`` (``a``, ``b``)."""

    kind: str
    modal: object = None  # ModalPlant
    a: np.ndarray | None = None
    b: np.ndarray | None = None


def run(plant: KernelPlant, rows: LoopRows, K: int, record: bool = False) -> dict:
    """Simulate every row of ``rows`` on ``plant`` for ``K`` samples.

    Returns
    -------
    dict
        ``sq, ab, kab`` (Σ e², Σ |e|, Σ k |e| of ``e = target − y``), ``max_s`` (max of ``y/final``),
        ``last`` (last sample with ``|y/final − 1| > band``, −1 if none), ``e0``, ``e1`` (that
        sample's and the next one's ``|y/final − 1|``), ``end_err`` (the last sample's),
        ``max_u`` (max |u|), ``finite`` (y and u finite at every sample), each (rows,); with
        ``record``, ``y`` and ``u`` (rows, K).
    """
    loops = compiled()
    n = rows.dr.size
    out = np.zeros((len(FIELDS), n))
    last = np.full(n, -1, dtype=np.int64)
    finite = np.ones(n, dtype=np.bool_)
    Y = np.empty((n, K if record else 0))
    U = np.empty((n, K if record else 0))
    args = (int(K), n, int(rows.r.shape[0]), rows.r, rows.d, rows.dr, rows.dy, rows.kiT, rows.k2, float(rows.cr),
            float(rows.pole), rows.notch, bool(rows.has_notch), rows.target, rows.final, float(rows.band),
            out, last, finite, Y, U, bool(record))
    if plant.kind == "arx":
        loops.run_arx(plant.a, plant.b, *args)
    else:
        mp = plant.modal
        loops.run_block(mp.pairs, mp.dense, mp.B, mp.C, *args)
    res = dict(zip(FIELDS, out), last=last, finite=finite)
    if record:
        res.update(y=Y, u=U)
    return res
