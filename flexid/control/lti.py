"""General discrete LTI helpers: ZOH discretisation, block-lifted simulation, frequency response,
and stability by matrix powers. Pure numpy/scipy.
"""

from __future__ import annotations

import numpy as np


def power_minus_identity(E: np.ndarray, m: int) -> np.ndarray:
    """``(I + E)^m − I`` by binary powers in the ``E`` form (no rounding of small E against I); E (..., M, M)."""
    R = np.zeros_like(E)
    Es = E.copy()
    while m:
        if m & 1:
            R = R + Es + R @ Es
        m >>= 1
        if m:
            Es = Es + Es + Es @ Es
    return R


def row_sum_max(A: np.ndarray) -> np.ndarray:
    """``A.sum(axis=2).max(axis=1)`` for (P, L, L), summed column by column in the same order.

    For L < 8 bit-identical to the reduction (numpy sums fewer than 8 terms left to right) and
    about twice as fast, numpy's per-row reduction overhead dominating; larger L use numpy
    (its blocked summation differs in the last bits from a left-to-right one).
    """
    L = A.shape[2]
    if L >= 8:
        return A.sum(axis=2).max(axis=1)
    s = A[:, :, 0].copy() if L == 1 else A[:, :, 0] + A[:, :, 1]
    for j in range(2, L):
        s += A[:, :, j]
    m = s[:, 0].copy()
    for i in range(1, s.shape[1]):
        np.maximum(m, s[:, i], out=m)
    return m


def stable_by_powers(Es: np.ndarray, no_integrator: np.ndarray, n: int, max_squarings: int = 64,
                      states: int | None = None) -> np.ndarray:
    """Stability of ``F`` from a power ``Fˢ = I + Es`` (P, M, M) by further squaring.

    Stable iff ``‖F^(s·2^j)‖∞ < 1`` for some ``j ≤ max_squarings``: ``ρ(F)^m ≤ ‖F^m‖`` makes the
    test sufficient, and for ``ρ < 1`` the powers tend to zero, so it is also necessary up to
    ``s·2^64`` samples (that is, for ρ < 1 − 1e-18). The norm is taken over the loop's states,
    the first ``states`` of them (default ``M − 1``: without the constant reference, the last
    state of the augmented loop) and, where ``no_integrator`` (Ki = 0), without the integrator
    state ``n`` (its pole z = 1 is cancelled: unreachable from rest).
    """
    P, M, _ = Es.shape
    L = M - 1 if states is None else int(states)
    if L < M:
        # the rows below L are those of the constant states (zero rows of Es), so the leading
        # L×L block of a power is the power of the leading block: square that block alone
        Es = np.ascontiguousarray(Es[:, :L, :L])
    stable = np.zeros(P, dtype=bool)
    active = np.arange(P)
    eye = np.eye(L)
    kz = no_integrator
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(max_squarings + 1):
            Fa = np.abs(Es + eye)
            if kz.any():
                Fa[kz, n, :] = 0.0
                Fa[kz, :, n] = 0.0
            norm = row_sum_max(Fa)
            ok = norm < 1.0
            stable[active[ok]] = True
            keep = ~ok & (norm < 1e150)  # NaN compares False: overflowed powers are unstable
            if not keep.any():
                break
            if not keep.all():
                active, Es, kz = active[keep], Es[keep], kz[keep]
            Es = Es + Es + np.matmul(Es, Es)  # (I + E)² − I
    return stable


def zoh_discretise(A: np.ndarray, B: np.ndarray, hold: int) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """The FD system seen at every ``hold``-th step with its input held in between.

    Returns
    -------
    Ad : ndarray (n, n)
        ``A^k``.
    Bd : ndarray (n,)
        ``Σ_{i<k} A^i B``.
    powers : list of ndarray
        ``A^i`` for ``i = 0 … k−1`` (the state ``i`` FD steps into a hold interval is
        ``A^i x_j + S_i B τ_j``).
    sums : list of ndarray (n,)
        ``S_i B = Σ_{l<i} A^l B`` for ``i = 0 … k−1``.
    """
    k = int(hold)
    if k < 1:
        raise ValueError(f"hold must be a positive integer, got {hold}")
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(-1)
    n = A.shape[0]
    powers = [np.eye(n)]
    sums = [np.zeros(n)]
    for _ in range(1, k):
        sums.append(sums[-1] + powers[-1] @ B)
        powers.append(A @ powers[-1])
    Ad = A @ powers[-1]
    Bd = sums[-1] + powers[-1] @ B
    return Ad, Bd, powers, sums


def simulate_lti(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, U: np.ndarray, block: int = 16
) -> np.ndarray:
    """Exact response of ``x⁺ = A x + B u``, ``y = C x + D u`` from rest, without a per-sample loop.

    Block lifting: with ``M = block``, the outputs of a block are ``O x_b + T u_b`` (``O`` the
    stacked ``C A^m``, ``T`` the lower block-Toeplitz matrix of Markov parameters), and the
    block-start states obey ``x_{b+1} = A^M x_b + Γ u_b``. Every product is a BLAS matrix
    product over all blocks; only the ``N/M`` block-start recursion is a Python loop.
    The result equals the sample-by-sample recursion up to rounding.

    Parameters
    ----------
    A : ndarray (n, n)
    B : ndarray (n, q)
    C : ndarray (p, n)
    D : ndarray (p, q)
    U : ndarray (N, q)
        Inputs, one row per sample.
    block : int
        Block length M. Larger blocks need fewer Python steps but sum longer products
        ``C A^m x``; on the paper's 20 µs loop (poles within 2e-5 of z = 1, 500 000 steps) the
        MSE of the step error agrees with a long-double recursion to 1e-10 at M = 16 and to
        2e-9 at M = 64 (measured), and M = 16 takes 0.05 s.

    Returns
    -------
    ndarray (N, p)
        Outputs; non-finite once an unstable system overflows.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    C = np.atleast_2d(np.asarray(C, dtype=float))
    D = np.atleast_2d(np.asarray(D, dtype=float))
    U = np.asarray(U, dtype=float)
    if U.ndim == 1:
        U = U[:, None]
    Nt, q = U.shape
    n, p = A.shape[0], C.shape[0]
    if Nt == 0:
        return np.zeros((0, p))
    M = int(max(1, min(block, Nt)))
    nb = -(-Nt // M)
    Upad = np.zeros((nb * M, q))
    Upad[:Nt] = U
    with np.errstate(over="ignore", invalid="ignore"):
        # O[m] = C A^m ; markov[m] = C A^m B ; AmB[m] = A^m B
        O = np.empty((M, p, n))
        AmB = np.empty((M, n, q))
        P = np.eye(n)
        for m in range(M):
            O[m] = C @ P
            AmB[m] = P @ B
            P = A @ P
        F = P  # A^M
        markov = np.einsum("mpn,nq->mpq", O, B)  # C A^m B
        # T[m, l] = D if l == m, C A^{m-1-l} B if l < m
        T = np.zeros((M, p, M, q))
        for m in range(M):
            T[m, :, m, :] = D
            if m:
                T[m, :, :m, :] = markov[m - 1 :: -1].transpose(1, 0, 2)[:, :m, :]
        T = T.reshape(M * p, M * q)
        # Γ u_b = Σ_l A^{M-1-l} B u_l
        Gam = AmB[::-1].transpose(1, 0, 2).reshape(n, M * q)
        Ub = Upad.reshape(nb, M * q)
        drive = Ub @ Gam.T  # (nb, n)
        X0 = np.empty((nb, n))
        x = np.zeros(n)
        for b in range(nb):
            X0[b] = x
            x = F @ x + drive[b]
        Y = X0 @ O.reshape(M * p, n).T + Ub @ T.T
    return Y.reshape(nb * M, p)[:Nt]


def state_space_frequency_response(A: np.ndarray, b: np.ndarray, c: np.ndarray, z: np.ndarray | None = None):
    """``c (zI − A)^{-1} b`` for many ``z``, through the complex Schur form (stable, O(n²) per point).

    ``A = Q T Qᴴ`` with ``T`` upper triangular; ``(zI − T) x = Qᴴb`` is one back-substitution
    ``x_i = (b_i + Σ_{j>i} T_ij x_j)/(z − T_ii)`` per point, vectorised over the points. Exact
    for defective ``A`` (the beam's rigid-body Jordan block at z = 1), where an
    eigen-decomposition would not be.

    Parameters
    ----------
    A : ndarray (n, n)
    b : ndarray (n,)
    c : ndarray (n,)
    z : ndarray (m,), complex, optional
        Points to evaluate at. If omitted, the Schur form is computed once and a function
        ``G(z)`` is returned (what :func:`flexid.metrics.stability_margins` calls repeatedly).

    Returns
    -------
    ndarray (m,), complex, or callable
    """
    import scipy.linalg

    T, Q = scipy.linalg.schur(np.asarray(A, dtype=float), output="complex")
    bt = Q.conj().T @ np.asarray(b, dtype=float).reshape(-1)
    ct = np.asarray(c, dtype=float).reshape(-1) @ Q
    n = T.shape[0]

    def G(zv):
        zv = np.atleast_1d(np.asarray(zv, dtype=complex))
        X = np.zeros((n, zv.size), dtype=complex)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for i in range(n - 1, -1, -1):
                acc = bt[i] + T[i, i + 1 :] @ X[i + 1 :] if i < n - 1 else np.full(zv.size, bt[i])
                X[i] = acc / (zv - T[i, i])
            return ct @ X

    return G if z is None else G(z)

