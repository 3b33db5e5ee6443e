"""Independent references the tests (and benchmarks/bench_tune.py) compare flexid against.

Everything here is written from the paper's equations with numpy/scipy only: nothing imports
flexid, so a bug in the package cannot leak into its own reference.

* :func:`literal_loop` -- the ARX plant and eq. 24's PID as per-sample difference equations.
* :func:`literal_fd_loop` -- the same PID around a discrete state-space plant (the FD beam at
  the controller rate), in physical units.
* :func:`zoh_hold` -- a discrete system seen every ``k`` steps with its input held (one matrix
  power of the augmented matrix).
* :func:`sequential_exact_rls` -- RLS (eqs. 12–14) row by row from a batch least-squares start.
* :func:`arx_regressor_rows` -- the ARX regressor φ(t) of each sample, lag by lag.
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


def literal_payload_loop(A0, B0, A1, B1, C, tip_mass, hold, change_sample, gains, N, Ts, notch, shaper,
                         u_scale, y_scale, r, load, noise, dither):
    """The adapt scenario with a fixed controller, one FD step at a time, written out.

    Beam: ``x = [q, q − q_prev]`` at Δt (physical state space, A0/B0 before the payload change, A1/B1
    after); at ``change_sample`` the tip entry of the difference half is scaled by ``m_old/m_new``
    (``tip_mass = (m_old, m_new)``, a pickup: the lumped momentum of the tip node kept). Each controller
    sample holds the torque over ``hold`` FD steps. Measurement ``y = (C[1] x + noise)/y_scale``.
    Shaper: ``ρ_j = Σ_i w_i r_{j−i}`` (r = r_0 before t = 0). Notch (biquad, coefficients
    ``(g, c1, c2, d1, d2)``): ``y_f[j] = g (y_j + c1 y_{j−1} + c2 y_{j−2}) − d1 y_f[j−1] − d2 y_f[j−2]``.
    2-DOF PID, gains ``(Kp, Ki, Kd, b)``: ``u = Kp (b ρ − y_f) + I + D`` with ``I ← I + Ki Ts (ρ − y_f)``
    (after use) and ``D_j = p D_{j−1} − Kd N (y_f[j] − y_f[j−1])``, ``p = 1 − N Ts``.
    Torque ``τ = u_scale (u + dither + load)``.

    Returns a dict of per-sample arrays: ``y``, ``u``, ``torque``, ``tip_displacement``, ``tip_deflection``.
    """
    K = len(r)
    kp, ki, kd, b = gains
    g, c1, c2, d1, d2 = notch
    w = np.asarray(shaper, dtype=float)
    p = 1.0 - N * Ts
    n = A0.shape[0] // 2
    x = np.zeros(A0.shape[0])
    A, B = A0, B0
    yp = [0.0, 0.0]
    yfp = [0.0, 0.0]
    I = D = 0.0
    out = {k: np.empty(K) for k in ("y", "u", "torque", "tip_displacement", "tip_deflection")}
    for j in range(K):
        if j == change_sample:
            x = x.copy()
            x[2 * n - 1] *= tip_mass[0] / tip_mass[1]
            A, B = A1, B1
        tip, defl = C[1] @ x, C[2] @ x
        y = (tip + noise[j]) / y_scale
        rho = sum(w[i] * (r[j - i] if j - i >= 0 else 0.0) for i in range(w.size))  # the arm at rest at 0 before t = 0
        yf = g * (y + c1 * yp[0] + c2 * yp[1]) - d1 * yfp[0] - d2 * yfp[1]
        D = p * D - kd * N * (yf - yfp[0])
        u = kp * (b * rho - yf) + I + D
        I += ki * Ts * (rho - yf)
        yp = [y, yp[0]]
        yfp = [yf, yfp[0]]
        tau = u_scale * (u + dither[j] + load[j])
        for _ in range(hold):
            x = A @ x + B * tau
        out["y"][j], out["u"][j], out["torque"][j] = y, u, tau
        out["tip_displacement"][j], out["tip_deflection"][j] = tip, defl
    return out



def _notch_quadratic(f0, zeta, Ts):
    """(c1, c2) of z² + c1 z + c2 with the roots exp((−ζω ± jω√(1−ζ²)) Ts), ω = 2π f0: the notch's
    zeros (ζ = ζz) or poles (ζ = ζp), as 3c27dcf wrote them."""
    w = 2 * np.pi * f0
    rr = np.exp(-zeta * w * Ts)
    wd = w * np.sqrt(max(0.0, 1.0 - zeta * zeta))
    return -2.0 * rr * np.cos(wd * Ts), rr * rr

def robust_responses(plants, gains, N, Ts, K, R, load_amplitude, two_dof, notch=None):
    """The per-sample recursion of flexid 3c27dcf's ``RobustCost.simulate``, written out.

    ``plants`` is a list of dense ``(A, B, C)`` (normalised units, ``x⁺ = A x + B v``,
    ``y = C x``), padded to one state size and stepped for the whole population at once,
    ``X ← X Aᵀ + v B``, in the same order of operations as that code. The controller is the
    shift-operator PID with state ``[ξ, η]``: ``u = ξ − Kd N² Ts η + Dr r − Dy y_f``,
    ``ξ⁺ = ξ + Ki Ts (r − y_f)``, ``η⁺ = p η + c r − y_f`` (``p = 1 − N Ts``; ``Dr = Kp b``,
    ``c = 0`` for the 2-DOF form, ``Dr = Kp + Kd N``, ``c = 1`` for eq. 24; ``Dy = Kp + Kd N``).
    ``notch = (frequency_hz, zeta_zero, zeta_pole)`` filters the measurement,
    ``y_f = g (z² + c1 z + c2)/(z² + d1 z + d2) y`` in controllable canonical form.

    Returns ``(y_step, u_step, y_load)``, each (nplants, P, K) (``y_load`` None without a load).
    """
    G = np.atleast_2d(np.asarray(gains, dtype=float))
    P, m = G.shape[0], len(plants)
    kp, ki, kd = G[:, 0], G[:, 1], G[:, 2]
    b = G[:, 3] if two_dof else np.ones(P)
    kdn = kd * N
    dy_ = kp + kdn
    dr_ = kp * b if two_dof else kp + kdn
    k2_ = kd * N * N * Ts
    ki_ = ki * Ts
    cr = 0.0 if two_dof else 1.0
    p = 1.0 - N * Ts
    n = max(A.shape[0] for A, _, _ in plants)
    Am = np.zeros((m, n, n))
    Bm = np.zeros((m, n))
    Cm = np.zeros((m, n))
    for i, (A, B, C) in enumerate(plants):
        k = A.shape[0]
        Am[i, :k, :k], Bm[i, :k], Cm[i, :k] = A, B, C
    AT = np.ascontiguousarray(Am.transpose(0, 2, 1))
    load = load_amplitude != 0.0
    S = 2 if load else 1
    r = np.concatenate([np.full(P, R), np.zeros(P)])[: S * P]
    d = np.concatenate([np.zeros(P), np.full(P, load_amplitude)])[: S * P]
    dr, dy, kiT, k2 = (np.tile(v, S) for v in (dr_, dy_, ki_, k2_))
    X = np.zeros((m, S * P, n))
    xi = np.zeros((m, S * P))
    eta = np.zeros((m, S * P))
    Y = np.empty((K, m, S * P))
    U = np.empty((K, m, S * P))
    Bb = Bm[:, None, :]
    Cc = Cm[:, :, None]
    if notch is not None:
        f0, zz, zp = notch
        c1_, c2_ = _notch_quadratic(f0, zz, Ts)
        d1, d2 = _notch_quadratic(f0, zp, Ts)
        g = (1.0 + d1 + d2) / (1.0 + c1_ + c2_)
        a11, a12, c1, c2, dn = -d1, -d2, g * (c1_ - d1), g * (c2_ - d2), g
        n1 = np.zeros((m, S * P))
        n2 = np.zeros((m, S * P))
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(K):
            y = np.matmul(X, Cc)[..., 0]
            if notch is None:
                yf = y
            else:
                yf = c1 * n1 + c2 * n2 + dn * y
                n1, n2 = a11 * n1 + a12 * n2 + y, n1
            u = xi - k2 * eta + dr * r - dy * yf
            Y[k] = y
            U[k] = u
            X = np.matmul(X, AT)
            X += (u + d)[..., None] * Bb
            xi += kiT * (r - yf)
            eta = p * eta + cr * r - yf
    Y = Y.transpose(1, 2, 0)
    U = U.transpose(1, 2, 0)
    return Y[:, :P], U[:, :P], (Y[:, P:] if load else None)


def step_metrics(y, Ts, final, band):
    """Overshoot (%), settling time (s) and the last sample's ``|y/final − 1|`` as 3c27dcf's
    ``batch_step_metrics`` (MATLAB stepinfo: settling interpolated between the last sample outside
    the band and the next one; inf if the last sample is outside)."""
    y = np.asarray(y, dtype=float)
    K = y.shape[-1]
    final = np.asarray(final, dtype=float)[..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        s = y / final
        err = np.abs(s - 1.0)
    overshoot = np.maximum(0.0, np.max(s, axis=-1) - 1.0) * 100.0
    outside = err > band
    any_out = outside.any(axis=-1)
    last = K - 1 - np.argmax(outside[..., ::-1], axis=-1)
    nxt = np.minimum(last + 1, K - 1)
    e0 = np.take_along_axis(err, last[..., None], -1)[..., 0]
    e1 = np.take_along_axis(err, nxt[..., None], -1)[..., 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(e0 != e1, (e0 - band) / (e0 - e1), 1.0)
    settling = np.where(any_out, (last + frac) * Ts, 0.0)
    settling = np.where(any_out & (last == K - 1), np.inf, settling)
    return overshoot, settling, err[..., -1]


def closed_loop_radius(A, B, C, gains, N, Ts, two_dof, notch=None):
    """Spectral radius of the PID (+ notch) closed around ``x⁺ = A x + B v``, ``y = C x``, per
    gain vector, from the eigenvalues of the loop matrix built here (the idle integrator of a
    ``Ki = 0`` controller, cancelled, parked at 0)."""
    G = np.atleast_2d(np.asarray(gains, dtype=float))
    n = A.shape[0]
    out = []
    for g in G:
        kp, ki, kd = g[:3]
        dy = kp + kd * N
        # controller states [ξ, η, (n1, n2)] driven by y_f; u = ξ − k2 η − dy y_f (+ r terms)
        Ac = [[1.0 if ki != 0 else 0.0, 0.0], [0.0, 1.0 - N * Ts]]
        By = [-ki * Ts, -1.0]
        Cc = [1.0 if ki != 0 else 0.0, -kd * N * N * Ts]
        if notch is None:
            nc = 2
            M = np.zeros((n + nc, n + nc))
            M[:n, :n] = A - dy * np.outer(B, C)
            M[:n, n:] = np.outer(B, Cc)
            M[n:, :n] = np.outer(By, C)
            M[n:, n:] = Ac
        else:
            f0, zz, zp = notch
            c1_, c2_ = _notch_quadratic(f0, zz, Ts)
            d1, d2 = _notch_quadratic(f0, zp, Ts)
            gg = (1.0 + d1 + d2) / (1.0 + c1_ + c2_)
            An = np.array([[-d1, -d2], [1.0, 0.0]])
            Cn = gg * np.array([c1_ - d1, c2_ - d2])
            Dn = gg
            # y_f = Cn xn + Dn y, xn⁺ = An xn + [1, 0] y
            M = np.zeros((n + 4, n + 4))
            M[:n, :n] = A - dy * Dn * np.outer(B, C)
            M[:n, n:n + 2] = np.outer(B, Cc)
            M[:n, n + 2:] = -dy * np.outer(B, Cn)
            M[n:n + 2, :n] = np.outer(By, C) * Dn
            M[n:n + 2, n:n + 2] = Ac
            M[n:n + 2, n + 2:] = np.outer(By, Cn)
            M[n + 2, :n] = C
            M[n + 2:, n + 2:] = An
        out.append(np.max(np.abs(np.linalg.eigvals(M))))
    return np.array(out)


def sensitivity_peak(A, B, C, gains, N, Ts, two_dof, notch=None, points=20000, local=601):
    """Ms = max over the unit circle of ``|1/(1 + C_fb(z) F(z) G(z))|``, refined: per gain vector,
    ``G(z) = C (zI − A)⁻¹ B`` by a direct solve at every point of a log grid (``points`` up to
    Nyquist) plus ``local`` points within ±30 half-power bandwidths of every lightly damped pole of
    ``A``; every local maximum on that grid is refined by ``scipy.optimize.minimize_scalar``
    (bounded, between its neighbours, xatol 1e-13 relative). ``C_fb = Kp + Kd N + Ki Ts/(z − 1)
    − Kd N² Ts/(z − p)`` (the feedback part of either PID form), ``F`` the notch of
    :func:`robust_responses` (or 1)."""
    from scipy.optimize import minimize_scalar

    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    wn = np.pi / Ts
    w = [np.geomspace(wn * 1e-5, wn, points)]
    for lam in np.linalg.eigvals(A):
        if lam.imag > 0:
            wr = np.angle(lam) / Ts
            half = max(-np.log(abs(lam)) / Ts, 1e-6 * wr)
            w.append(wr + half * np.linspace(-30, 30, local))
    w = np.unique(np.concatenate(w))
    w = w[(w > 0) & (w <= wn)]
    p = 1.0 - N * Ts
    if notch is not None:
        f0, zz, zp = notch
        c1, c2 = _notch_quadratic(f0, zz, Ts)
        d1, d2 = _notch_quadratic(f0, zp, Ts)
        g = (1.0 + d1 + d2) / (1.0 + c1 + c2)

    def plant(z):
        return np.array([C @ np.linalg.solve(zi * np.eye(n) - A, B) for zi in np.atleast_1d(z)])

    Gw = plant(np.exp(1j * w * Ts))
    out = []
    for kp, ki, kd in np.atleast_2d(gains)[:, :3]:
        def S(wv, G=None):
            z = np.exp(1j * np.atleast_1d(wv) * Ts)
            G = plant(z) if G is None else G
            c = kp + kd * N + ki * Ts / (z - 1.0) - kd * N * N * Ts / (z - p)
            if notch is not None:
                c = c * g * (z * z + c1 * z + c2) / (z * z + d1 * z + d2)
            return np.abs(1.0 / (1.0 + c * G))

        s = S(w, Gw)
        best = s.max()
        for j in np.flatnonzero((s[1:-1] >= s[:-2]) & (s[1:-1] >= s[2:])) + 1:
            r = minimize_scalar(lambda x: -S(x)[0], bounds=(w[j - 1], w[j + 1]), method="bounded",
                                options={"xatol": 1e-13 * w[j]})
            best = max(best, -r.fun)
        out.append(best)
    return np.array(out)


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


def arx_regressor_rows(w, u, na: int, nb: int, nk: int) -> np.ndarray:
    """Row t: ``φ(t) = [−w(t−1) … −w(t−na), u(t−nk) … u(t−nk−nb+1)]``, samples before t = 0 zero (at rest)."""
    w = np.asarray(w, dtype=float)
    u = np.asarray(u, dtype=float)
    rows = np.zeros((w.size, na + nb))
    for t in range(w.size):
        for i in range(1, na + 1):
            rows[t, i - 1] = -w[t - i] if t - i >= 0 else 0.0
        for j in range(nb):
            rows[t, na + j] = u[t - nk - j] if t - nk - j >= 0 else 0.0
    return rows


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


def clipping_literal(x) -> dict:
    """summary.json's clipping figures of one channel by a literal loop over the samples: the fraction of
    samples at the channel's maximum and at its minimum, and the longest run of consecutive samples at either."""
    hi, lo = max(x), min(x)
    best = run_hi = run_lo = 0
    for v in x:
        run_hi = run_hi + 1 if v == hi else 0
        run_lo = run_lo + 1 if v == lo else 0
        best = max(best, run_hi, run_lo)
    return {"fraction_at_max": sum(1 for v in x if v == hi) / len(x), "fraction_at_min": sum(1 for v in x if v == lo) / len(x),
            "longest_run_at_extreme": best}
