"""Independent references the tests (and benchmarks/bench_tune.py) compare flexid against.

Everything here is written from the paper's equations with numpy/scipy only: nothing imports
flexid, so a bug in the package cannot leak into its own reference.

* :func:`literal_loop` -- the ARX plant and eq. 24's PID as per-sample difference equations.
* :func:`literal_fd_loop` -- the same PID around a discrete state-space plant (the FD beam at
  the controller rate), in physical units.
* :func:`zoh_hold` -- a discrete system seen every ``k`` steps with its input held (one matrix
  power of the augmented matrix).
* :func:`sequential_exact_rls` -- RLS (eqs. 12–14) row by row from a batch least-squares start.
* :func:`clock_grid` -- the sample indices where a clocked PRBS may switch.
* :func:`pid_polynomials`, :func:`step_cost_lfilter` -- eq. 24 as z⁻¹ polynomials and the
  straightforward per-candidate cost evaluator (``np.roots`` + ``lfilter``), trustworthy only at
  coarse sample times (the closed-loop polynomial loses its digits near z = 1).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter


def literal_loop(a, b, kp, ki, kd, N, Ts, r, d=None, dtype=float):
    """Per-sample difference equations, written out: ARX plant (nk = 1) and eq. 24's three terms.

    y_k = −Σ a_i y_{k−i} + Σ b_i v_{k−i} (v = u + d: the disturbance enters at the plant
    input, after the controller); e_k = r_k − y_k; I_k = I_{k−1} + Ki Ts e_{k−1} (forward
    Euler); D_k = p D_{k−1} + Kd N (e_k − e_{k−1}), p = 1 − N Ts; u_k = Kp e_k + I_k + D_k.

    Returns y, u (the controller output, before d) and e.
    """
    K = len(r)
    d = np.zeros(K) if d is None else d
    f = dtype
    a = [f(x) for x in a]
    b = [f(x) for x in b]
    kp, ki, kd, N, Ts = f(kp), f(ki), f(kd), f(N), f(Ts)
    p = f(1) - N * Ts
    ys, vs = [f(0)] * len(a), [f(0)] * len(b)  # most recent first
    I = D = e_prev = f(0)
    y_out, u_out, e_out = [], [], []
    for k in range(K):
        y = f(0)
        for i in range(len(a)):
            y -= a[i] * ys[i]
        for i in range(len(b)):
            y += b[i] * vs[i]
        e = f(r[k]) - y
        D = p * D + kd * N * (e - e_prev)
        u = kp * e + I + D
        I = I + ki * Ts * e
        e_prev = e
        ys = [y] + ys[:-1]
        vs = [u + f(d[k])] + vs[:-1]
        y_out.append(y)
        u_out.append(u)
        e_out.append(e)
    return np.array(y_out), np.array(u_out), np.array(e_out)


def zoh_hold(A, B, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``x_{j+1} = A x_j + B τ_j`` seen every ``k`` steps with τ held: ``(A^k, Σ_{i<k} A^i B)``.

    Both come out of one power of the augmented matrix ``[[A, B], [0, 1]]`` (the discrete
    counterpart of the augmented exponential of ``scipy.signal.cont2discrete``).
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(-1)
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A
    M[:n, n] = B
    M[n, n] = 1.0
    Mk = np.linalg.matrix_power(M, int(k))
    return Mk[:n, :n], Mk[:n, n]


def literal_fd_loop(Ad, Bd, C, measured, kp, ki, kd, N, Ts, u_scale, y_scale, r, d=None):
    """Eq. 24's PID around a discrete plant at the controller rate, one sample at a time.

    ``y_j = C[measured] x_j / y_scale`` (normalised measurement), ``e_j = r_j − y_j``, the PID
    terms as in :func:`literal_loop`, hub torque ``τ_j = u_scale (u_j + d_j)`` (N m; the
    disturbance is added to the controller output), ``x_{j+1} = Ad x_j + Bd τ_j``.

    Returns a dict of per-sample arrays: ``y`` (normalised), ``u``, ``torque`` (N m) and
    ``outputs`` (K, rows of C) in physical units.
    """
    K = len(r)
    d = np.zeros(K) if d is None else d
    C = np.atleast_2d(C)
    p = 1.0 - N * Ts
    x = np.zeros(Ad.shape[0])
    I = D = e_prev = 0.0
    y, u, tq, out = np.empty(K), np.empty(K), np.empty(K), np.empty((K, C.shape[0]))
    for j in range(K):
        out[j] = C @ x
        y[j] = out[j, measured] / y_scale
        e = r[j] - y[j]
        D = p * D + kd * N * (e - e_prev)
        u[j] = kp * e + I + D
        I += ki * Ts * e
        e_prev = e
        tq[j] = u_scale * (u[j] + d[j])
        x = Ad @ x + Bd * tq[j]
    return {"y": y, "u": u, "torque": tq, "outputs": out}


def pid_polynomials(kp, ki, kd, N, Ts) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 24, ``C = Kp + Ki Ts/(z − 1) + Kd N/(1 + N Ts/(z − 1))``, as ``Nc(z⁻¹)/Dc(z⁻¹)``.

    Over the common denominator ``(1 − z⁻¹)(1 − p z⁻¹)``, ``p = 1 − N Ts``.
    """
    p = 1.0 - N * Ts
    Nc = np.array([kp + kd * N, -kp * (1 + p) + ki * Ts - 2 * kd * N, kp * p - ki * Ts * p + kd * N])
    Dc = np.array([1.0, -(1 + p), p])
    return Nc, Dc


def step_cost_lfilter(a, b, gains, N: float, Ts: float, samples: int, reference: float = 1.0) -> np.ndarray:
    """The straightforward cost evaluator (eq. 25): per candidate, ``np.roots`` for stability and
    ``lfilter`` of the error ``e = Dc·A/Q · r`` with ``Q = Dc·A + Nc·B`` (nk = 1).

    ``inf`` for an unstable loop (the integrator root z = 1 of a ``Ki = 0`` loop is cancelled and
    not counted). Only trustworthy at coarse sample times (≳ 1e-4 s), where ``Q`` is well
    conditioned. The speed baseline of benchmarks/bench_tune.py.
    """
    A = np.concatenate([[1.0], np.atleast_1d(np.asarray(a, dtype=float))])
    B = np.concatenate([[0.0], np.atleast_1d(np.asarray(b, dtype=float))])
    G = np.atleast_2d(np.asarray(gains, dtype=float))
    r = np.full(int(samples), float(reference))
    out = np.full(G.shape[0], np.inf)
    for i, (kp, ki, kd) in enumerate(G):
        Nc, Dc = pid_polynomials(kp, ki, kd, N, Ts)
        DA, NB = np.convolve(Dc, A), np.convolve(Nc, B)
        Q = np.zeros(max(DA.size, NB.size))
        Q[: DA.size] += DA
        Q[: NB.size] += NB
        roots = np.roots(Q)
        if ki == 0:
            roots = np.delete(roots, np.argmin(np.abs(roots - 1.0)))
        if roots.size and np.abs(roots).max() >= 1.0:
            continue
        e = lfilter(DA, Q, r)
        v = float(np.mean(e * e))
        out[i] = v if np.isfinite(v) else np.inf
    return out


def sequential_exact_rls(phi, target, snapshot_rows, full_rank_ratio: float = 1e-13):
    """The textbook RLS of eqs. 12–14 (γ = 1), started from batch least squares, one row at a time.

    The recursion starts at the first snapshot (a row count of ``snapshot_rows``) whose rows have
    full rank: smallest/largest singular value above ``full_rank_ratio``. There β is the batch
    least-squares solution and P = (ΦᵀΦ)⁻¹; every later row applies K = Pφ/(1 + φᵀPφ),
    β ← β + K(y − φᵀβ), P ← P − KφᵀP. Snapshots before the start hold the starting β.

    Returns
    -------
    start : int
        Rows solved in batch.
    trajectory : ndarray, shape (len(snapshot_rows), p)
        β after each snapshot's rows.
    """
    phi = np.asarray(phi, dtype=float)
    target = np.asarray(target, dtype=float)
    start_snapshot = None
    for j, rows in enumerate(snapshot_rows):
        s = np.linalg.svd(phi[:rows], compute_uv=False)
        if s.size == phi.shape[1] and s[-1] > full_rank_ratio * s[0]:
            start_snapshot = j
            break
    if start_snapshot is None:
        raise ValueError("no snapshot has full rank")
    start = int(snapshot_rows[start_snapshot])
    beta = np.linalg.lstsq(phi[:start], target[:start], rcond=None)[0]
    P = np.linalg.inv(phi[:start].T @ phi[:start])
    trajectory = np.empty((len(snapshot_rows), phi.shape[1]))
    trajectory[: start_snapshot + 1] = beta
    row = start
    for j in range(start_snapshot + 1, len(snapshot_rows)):
        for t in range(row, int(snapshot_rows[j])):
            f = phi[t]
            K = P @ f / (1.0 + f @ P @ f)
            beta = beta + K * (target[t] - f @ beta)
            P = P - np.outer(K, f @ P)
        row = int(snapshot_rows[j])
        trajectory[j] = beta
    return start, trajectory


def clock_grid(n_samples: int, time_step: float, clock: float, start: float) -> list[int]:
    """Sample indices where a PRBS on a clock may change sign (docs/contract.md §2.1).

    The sequence begins at sample s = round(start/Δt) (zero before) and its j-th clock period
    begins at s + ⌊j·clock/Δt + ½⌋ (the edge j·clock rounded to the nearest sample, half up).
    """
    s = int(round(start / time_step))
    grid = [s]
    j = 1
    while True:
        edge = s + int(np.floor(j * clock / time_step + 0.5))
        if edge >= n_samples:
            return grid
        grid.append(edge)
        j += 1
