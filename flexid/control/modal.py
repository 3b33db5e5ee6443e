"""A real block-diagonal (modal) basis of a discrete plant, for the per-sample kernel of
:mod:`flexid.control.kernel`: with ``x = T z``, ``z⁺ = Λ z + T⁻¹B v``, ``y = C T z`` and ``Λ``
made of 2×2 blocks, one step costs O(n) instead of the dense O(n²).

An FD beam seen through a zero-order hold has simple, lightly damped complex pole pairs (one
real 2×2 block each, ``[Re v, Im v]`` of the eigenvector) and the rigid body's double pole at
``z = 1``, which is defective (a Jordan block): its eigenvectors are parallel, so that cluster is
given an orthonormal basis of its invariant subspace from an ordered real Schur form instead. The
basis is accepted only if it reproduces ``A`` (``‖T Λ T⁻¹ − A‖ ≤ RECONSTRUCTION_TOLERANCE ‖A‖``)
with a condition number below :data:`MAX_CONDITION`; otherwise the plant keeps its dense
matrices (``ModalPlant.pairs`` empty) and the kernel steps it densely. Real eigenvalues are
paired into diagonal 2×2 blocks (an odd one out gets a padding state with zero input and output).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: eigenvalues closer than this (relative to max(1, |λ|)) form one cluster with a Schur basis
CLUSTER_TOLERANCE = 1e-6
#: largest accepted condition number of the modal basis T
MAX_CONDITION = 1e8
#: largest accepted ‖T Λ T⁻¹ − A‖_F / ‖A‖_F of the block-diagonal Λ
RECONSTRUCTION_TOLERANCE = 1e-12


@dataclass(frozen=True)
class ModalPlant:
    """``x⁺ = A x + B v``, ``y = C x`` as ``pairs`` 2×2 blocks and a dense remainder.

    Attributes
    ----------
    pairs : ndarray (m, 2, 2)
        The 2×2 diagonal blocks of Λ (states ``2i, 2i+1``).
    dense : ndarray (d, d)
        A dense block after the pairs (the whole plant when no modal basis was accepted).
    B, C : ndarray (2m + d,)
        Input and output vectors in the new coordinates ``z`` (``x = T z``; padding states have zero
        columns of ``T``).
    """

    pairs: np.ndarray
    dense: np.ndarray
    B: np.ndarray
    C: np.ndarray

    @property
    def modal(self) -> bool:
        return self.pairs.shape[0] > 0 and self.dense.shape[0] == 0


def _clusters(lam: np.ndarray) -> list[list[int]]:
    """Indices of eigenvalues grouped by proximity (a conjugate pair is two clusters of one)."""
    left = list(range(lam.size))
    out = []
    while left:
        i = left.pop(0)
        group = [i]
        for j in list(left):
            if abs(lam[j] - lam[i]) <= CLUSTER_TOLERANCE * max(1.0, abs(lam[i])):
                group.append(j)
                left.remove(j)
        out.append(group)
    return out


def _cluster_basis(A: np.ndarray, center: complex, size: int) -> np.ndarray:
    """Orthonormal basis of the invariant subspace of the ``size`` eigenvalues nearest ``center``."""
    from scipy.linalg import schur

    lam = np.linalg.eigvals(A)
    dist = np.sort(np.abs(lam - center))
    # halfway (geometrically) between the cluster and the next eigenvalue: the Schur form's own
    # eigenvalues differ from eigvals' by rounding, so the cut must not sit at a cluster member
    radius = np.sqrt(max(dist[size - 1], 1e-300) * dist[size]) if dist.size > size else np.inf
    _, Q, sdim = schur(A, output="real", sort=lambda re, im: abs(complex(re, im) - center) <= radius)
    if sdim != size:
        raise np.linalg.LinAlgError("cluster not separated")
    return Q[:, :size]


def modal_plant(A, B, C) -> ModalPlant:
    """The real block-diagonal form of ``(A, B, C)``, or the plant as one dense block (no change of basis) when
    it is not accurate."""
    from scipy.linalg import block_diag

    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).ravel()
    C = np.asarray(C, dtype=float).ravel()
    n = A.shape[0]
    try:
        lam, V = np.linalg.eig(A)
        blocks, singles = [], []
        for group in _clusters(lam):
            l0 = lam[group[0]]
            if len(group) > 1:
                if abs(l0.imag) > CLUSTER_TOLERANCE or len(group) != 2:
                    raise np.linalg.LinAlgError("complex or large defective cluster")
                blocks.append(_cluster_basis(A, complex(l0.real, 0.0), 2))
            elif abs(l0.imag) <= 0.0:
                v = V[:, group[0]].real
                singles.append(v / np.linalg.norm(v))
            elif l0.imag > 0:
                v = V[:, group[0]]
                # rotate so that Re v ⟂ Im v (the best-conditioned real pair)
                theta = 0.5 * np.angle(np.sum(v * v))
                v = v * np.exp(-1j * theta)
                blocks.append(np.column_stack([v.real, v.imag]) / np.linalg.norm(v))
        pad = len(singles) % 2 == 1  # the odd real eigenvalue out gets a padding state (a zero column of T)
        if pad:
            singles.append(singles[-1] * 0.0)
        cols = blocks + [np.column_stack(singles[i:i + 2]) for i in range(0, len(singles), 2)]
        T = np.concatenate(cols, axis=1) if cols else np.zeros((n, 0))
        m = T.shape[1] // 2
        keep = np.ones(T.shape[1], dtype=bool)
        if pad:  # the last column
            keep[-1] = False
        Tk = T[:, keep]
        if Tk.shape[1] != n:
            raise np.linalg.LinAlgError("basis does not span the state space")
        cond = float(np.linalg.cond(Tk))
        if not np.isfinite(cond) or cond > MAX_CONDITION:
            raise np.linalg.LinAlgError(f"modal basis condition {cond:.3g}")
        Lk = np.linalg.solve(Tk, A @ Tk)
        Bk = np.linalg.solve(Tk, B)
        Lam = np.zeros((2 * m, 2 * m))
        Lam[np.ix_(keep, keep)] = Lk
        pairs = np.array([Lam[2 * i:2 * i + 2, 2 * i:2 * i + 2] for i in range(m)]).reshape(m, 2, 2)
        # reconstruction check of the block-diagonal part alone
        bd = block_diag(*pairs)
        Ar = Tk @ bd[np.ix_(keep, keep)] @ np.linalg.inv(Tk)
        if np.linalg.norm(Ar - A) > RECONSTRUCTION_TOLERANCE * np.linalg.norm(A):
            raise np.linalg.LinAlgError("block-diagonal form does not reproduce A")
        Bz = np.zeros(2 * m)
        Bz[keep] = Bk
        return ModalPlant(pairs, np.zeros((0, 0)), Bz, C @ T)
    except np.linalg.LinAlgError:
        return ModalPlant(np.zeros((0, 2, 2)), np.array(A), B.copy(), C.copy())
