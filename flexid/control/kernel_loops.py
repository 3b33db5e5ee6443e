"""The numba loops of :mod:`flexid.control.kernel` (imported by it on first use only: this module
imports numba, which the rest of flexid never needs). See that module for what they compute.
"""

import numba
import numpy as np

# fastmath "contract" only: a·b + c may be one fused multiply-add (rounded once); no reassociation,
# so every sum keeps its order (docs/performance.md)
jit = numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
#: the per-sample helpers, inlined into their callers (numba IR inlining): a call per helper per
#: sample (per block, for the plant's 2×2 blocks) cost as much as the arithmetic on 30-60 rows
helper = numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"}, inline="always")


# Rows are grouped by scenario (``scen`` = 0 … S−1 in blocks of equal size), so the loops below
# run over each scenario's rows with its r, d and target as scalars (contiguous, vectorised).
@helper
def controller_out(y, k, S, rr, dr, dy, k2, xi, eta, n1, n2, notch, has_notch, yf, u):
    """``y_f`` (the notch on ``y``, or ``y``) and ``u = ξ − k2 η + dr r − dy y_f`` for every row."""
    a11, a12, c1, c2, dn = notch[0], notch[1], notch[2], notch[3], notch[4]
    if has_notch:
        for i in range(y.size):
            f = c1 * n1[i] + c2 * n2[i] + dn * y[i]
            t = a11 * n1[i] + a12 * n2[i] + y[i]
            n2[i] = n1[i]
            n1[i] = t
            yf[i] = f
    else:
        for i in range(y.size):
            yf[i] = y[i]
    P = y.size // S
    for sc in range(S):
        r = rr[sc, k]
        for i in range(sc * P, (sc + 1) * P):
            u[i] = xi[i] - k2[i] * eta[i] + dr[i] * r - dy[i] * yf[i]


@helper
def controller_update(k, S, rr, kiT, cr, pole, xi, eta, yf):
    P = xi.size // S
    for sc in range(S):
        r = rr[sc, k]
        a, b = sc * P, (sc + 1) * P
        integrate(xi, kiT, r, yf, a, b)
        filter_step(eta, pole, cr * r, yf, a, b)


@helper
def integrate(xi, kiT, r, yf, a, b):
    for i in range(a, b):
        xi[i] += kiT[i] * (r - yf[i])


@helper
def filter_step(eta, pole, c, yf, a, b):
    for i in range(a, b):
        eta[i] = pole * eta[i] + c - yf[i]


@helper
def plant_input(k, S, dd, u, v):
    """``v = u + d`` per row."""
    P = u.size // S
    for sc in range(S):
        d = dd[sc, k]
        for i in range(sc * P, (sc + 1) * P):
            v[i] = u[i] + d


@helper
def measure(k, y, u, S, target, final, band, out, last, finite, Y, U, record):
    """Accumulate the sums and extremes of sample ``k`` (simple loops over rows, each vectorised)."""
    if record:
        for i in range(y.size):
            Y[i, k] = y[i]
            U[i, k] = u[i]
    P = y.size // S
    for sc in range(S):
        a, b = sc * P, (sc + 1) * P
        error_sums(out[0], out[1], out[2], target[sc], float(k), y, a, b)
    check_finite(finite, y, u)
    band_track(k, y, final, band, out[3], out[4], out[5], out[6], last)
    peak(k, u, out[7])


@helper
def error_sums(sq, ab, kab, tg, fk, y, a, b):
    for i in range(a, b):
        e = tg - y[i]
        sq[i] += e * e
        ae = abs(e)
        ab[i] += ae
        kab[i] += fk * ae


@helper
def check_finite(finite, y, u):
    for i in range(y.size):
        finite[i] = finite[i] & (y[i] - y[i] == 0.0) & (u[i] - u[i] == 0.0)


@helper
def band_track(k, y, final, band, max_s, e0, e1, end_err, last):
    first = k == 0
    for i in range(y.size):
        s = y[i] / final[i]
        max_s[i] = s if (first | (s > max_s[i])) else max_s[i]
        err = abs(s - 1.0)
        o = err > band
        e1[i] = err if (o | (last[i] == k - 1)) else e1[i]
        e0[i] = err if o else e0[i]
        last[i] = k if o else last[i]
        end_err[i] = err


@helper
def peak(k, u, max_u):
    first = k == 0
    for i in range(u.size):
        au = abs(u[i])
        max_u[i] = au if (first | (au > max_u[i])) else max_u[i]


@helper
def block_step(p, q, v, yn, a00, a01, a10, a11, b0, b1, c0, c1):
    """One 2×2 block for every row: ``[p, q] ← Λ_j [p, q] + b v``, ``yn += c·[p, q]``."""
    for i in range(v.size):
        z0, z1 = p[i], q[i]
        w0 = a00 * z0 + a01 * z1 + b0 * v[i]
        w1 = a10 * z0 + a11 * z1 + b1 * v[i]
        p[i] = w0
        q[i] = w1
        yn[i] += c0 * w0 + c1 * w1


@jit
def run_block(pairs, dense, B, C, K, rows, S, rr, dd, dr, dy, kiT, k2, cr, pole, notch, has_notch,
              target, final, band, out, last, finite, Y, U, record):
    m = pairs.shape[0]
    nd = dense.shape[0]
    x0 = np.zeros((m, rows))
    x1 = np.zeros((m, rows))
    xd = np.zeros((nd, rows))
    xt = np.zeros((nd, rows))
    xi = np.zeros(rows)
    eta = np.zeros(rows)
    n1 = np.zeros(rows)
    n2 = np.zeros(rows)
    y = np.zeros(rows)  # y_k = C x_k (x_0 = 0)
    yn = np.zeros(rows)
    yf = np.zeros(rows)
    u = np.zeros(rows)
    v = np.zeros(rows)
    for k in range(K):
        controller_out(y, k, S, rr, dr, dy, k2, xi, eta, n1, n2, notch, has_notch, yf, u)
        measure(k, y, u, S, target, final, band, out, last, finite, Y, U, record)
        plant_input(k, S, dd, u, v)
        yn[:] = 0.0
        # x⁺ = Λ x + B v block by block, and y⁺ = C x⁺ accumulated in the same pass
        for j in range(m):
            a00, a01, a10, a11 = pairs[j, 0, 0], pairs[j, 0, 1], pairs[j, 1, 0], pairs[j, 1, 1]
            b0, b1 = B[2 * j], B[2 * j + 1]
            c0, c1 = C[2 * j], C[2 * j + 1]
            block_step(x0[j], x1[j], v, yn, a00, a01, a10, a11, b0, b1, c0, c1)
        if nd:
            for j in range(nd):
                for i in range(rows):
                    xt[j, i] = 0.0
                for l in range(nd):
                    ajl = dense[j, l]
                    for i in range(rows):
                        xt[j, i] += ajl * xd[l, i]
                bj = B[2 * m + j]
                for i in range(rows):
                    xt[j, i] += bj * v[i]
            for j in range(nd):
                cj = C[2 * m + j]
                for i in range(rows):
                    xd[j, i] = xt[j, i]
                    yn[i] += cj * xt[j, i]
        controller_update(k, S, rr, kiT, cr, pole, xi, eta, yf)
        y, yn = yn, y


@helper
def axpy(y, a, x):
    for i in range(y.size):
        y[i] += a * x[i]


@jit
def run_arx(a, b, K, rows, S, rr, dd, dr, dy, kiT, k2, cr, pole, notch, has_notch,
            target, final, band, out, last, finite, Y, U, record):
    na, nb = a.size, b.size
    yh = np.zeros((max(na, 1), rows))  # yh[(k - 1 - i) % na] = y(k − 1 − i)
    vh = np.zeros((max(nb, 1), rows))
    xi = np.zeros(rows)
    eta = np.zeros(rows)
    n1 = np.zeros(rows)
    n2 = np.zeros(rows)
    y = np.zeros(rows)
    yf = np.zeros(rows)
    u = np.zeros(rows)
    for k in range(K):
        y[:] = 0.0
        for j in range(na):
            axpy(y, -a[j], yh[(k - 1 - j) % na])
        for j in range(nb):
            axpy(y, b[j], vh[(k - 1 - j) % nb])
        controller_out(y, k, S, rr, dr, dy, k2, xi, eta, n1, n2, notch, has_notch, yf, u)
        measure(k, y, u, S, target, final, band, out, last, finite, Y, U, record)
        if na:
            h = k % na
            for i in range(rows):
                yh[h, i] = y[i]
        if nb:
            h = k % nb
            plant_input(k, S, dd, u, vh[h])
        controller_update(k, S, rr, kiT, cr, pole, xi, eta, yf)


# -- frequency domain: the Nyquist count, Ms on the grid and its refinement -----------------------
@jit
def scan_contour(dy, rI, rf, H, gstart, ratio, maxloc, minf2, wind, valid, loc, nloc):
    """For each plant i and candidate c: ``f = 1 + C_fb G = 1 + dy H0 + rI H1 + rf H2`` on the upper
    contour, ``H[i] = [Re H0, Im H0, Re H1, Im H1, Re H2, Im H2]`` (6, W): ``H0 = F G``,
    ``H1 = F G/(z − 1)``, ``H2 = F G/(z − p)`` (``C_fb = (dy + rI/(z − 1) + rf/(z − p)) F``).

    Writes ``minf2`` (least ``|f|²`` on the unit-circle part, from ``gstart``), ``wind`` (Δ arg f / π
    along the contour, the winding number of the closed contour, counted by crossings of the
    negative real axis), ``valid`` (every step turns by less than 90°, so the count is
    unambiguous) and the indices of the local minima of ``|f|`` with ``|f|² ≤ ratio · minf2``
    (at most ``maxloc``).
    """
    nplants = H.shape[0]
    W = H.shape[2]
    P = dy.size
    fr = np.empty(W)
    fi = np.empty(W)
    f2 = np.empty(W)
    for i in range(nplants):
        hr0, hi0, hr1, hi1, hr2, hi2 = H[i, 0], H[i, 1], H[i, 2], H[i, 3], H[i, 4], H[i, 5]
        for c in range(P):
            a, b, e = dy[c], rI[c], rf[c]
            for k in range(W):
                x = 1.0 + a * hr0[k] + b * hr1[k] + e * hr2[k]
                y = a * hi0[k] + b * hi1[k] + e * hi2[k]
                fr[k] = x
                fi[k] = y
                f2[k] = x * x + y * y
            m = np.inf
            for k in range(gstart, W):
                if f2[k] < m:
                    m = f2[k]
            minf2[i, c] = m
            turn = 0
            cross = 0
            for k in range(W - 1):
                turn += fr[k + 1] * fr[k] + fi[k + 1] * fi[k] <= 0.0
                neg = fr[k] < 0.0
                cross += neg and fi[k] > 0.0 and fi[k + 1] < 0.0
                cross -= neg and fi[k] < 0.0 and fi[k + 1] > 0.0
                turn += k > 0 and neg and fi[k] == 0.0  # exactly on the negative real axis: not counted
            # the ends are real: take the sign of Im from the neighbour
            s0 = fi[1] if fi[0] == 0.0 else fi[0]
            s1 = fi[W - 2] if fi[W - 1] == 0.0 else fi[W - 1]
            t0 = 0.0 if fr[0] > 0.0 else (1.0 if s0 >= 0.0 else -1.0)
            t1 = 0.0 if fr[W - 1] > 0.0 else (1.0 if s1 >= 0.0 else -1.0)
            wind[i, c] = t1 - t0 + 2 * cross
            valid[i, c] = turn == 0 and np.isfinite(m)
            n = 0
            lim = ratio * m
            for k in range(gstart, W):
                v = f2[k]
                if v > lim:
                    continue
                left = f2[k - 1] if k > gstart else np.inf
                right = f2[k + 1] if k < W - 1 else np.inf
                if v <= left and v <= right and n < maxloc:
                    loc[i, c, n] = k
                    n += 1
            nloc[i, c] = n


@helper
def _f2(w, Ts, dy, rI, rf, pole, notch_c, has_notch, kind, pairs, B, C, a, bb):
    """``|1 + C_fb(z) G(z)|²`` at ``z = exp(j w Ts)`` (block plant or ARX plant)."""
    z = np.exp(1j * w * Ts)
    cf = dy + rI / (z - 1.0) + rf / (z - pole)
    if has_notch:
        g, c1, c2, d1, d2 = notch_c[0], notch_c[1], notch_c[2], notch_c[3], notch_c[4]
        cf = cf * (g * (z * z + c1 * z + c2) / (z * z + d1 * z + d2))
    G = 0.0 + 0.0j
    if kind == 0:
        for j in range(pairs.shape[0]):
            a00, a01, a10, a11 = pairs[j, 0, 0], pairs[j, 0, 1], pairs[j, 1, 0], pairs[j, 1, 1]
            det = (z - a00) * (z - a11) - a01 * a10
            b0, b1 = B[2 * j], B[2 * j + 1]
            x0 = ((z - a11) * b0 + a01 * b1) / det
            x1 = (a10 * b0 + (z - a00) * b1) / det
            G += C[2 * j] * x0 + C[2 * j + 1] * x1
    else:
        zi = 1.0 / z
        num = 0.0 + 0.0j
        den = 1.0 + 0.0j
        p = zi
        for j in range(max(a.size, bb.size)):
            if j < a.size:
                den += a[j] * p
            if j < bb.size:
                num += bb[j] * p
            p = p * zi
        G = num / den
    f = 1.0 + cf * G
    return f.real * f.real + f.imag * f.imag


@jit
def refine_minima(lo, hi, cand, Ts, dy, rI, rf, pole, notch_c, has_notch, kind, pairs, B, C, a, bb, rtol, out):
    """Golden-section minimisation of ``|f(w)|²`` in each bracket ``[lo_b, hi_b]`` (candidate ``cand_b``)."""
    g = 0.3819660112501051
    for b in range(lo.size):
        c = cand[b]
        x0, x3 = lo[b], hi[b]
        x1 = x0 + g * (x3 - x0)
        x2 = x3 - g * (x3 - x0)
        f1 = _f2(x1, Ts, dy[c], rI[c], rf[c], pole, notch_c, has_notch, kind, pairs, B, C, a, bb)
        f2 = _f2(x2, Ts, dy[c], rI[c], rf[c], pole, notch_c, has_notch, kind, pairs, B, C, a, bb)
        while x3 - x0 > rtol * x1:
            if f1 < f2:
                x3, x2, f2 = x2, x1, f1
                x1 = x0 + g * (x3 - x0)
                f1 = _f2(x1, Ts, dy[c], rI[c], rf[c], pole, notch_c, has_notch, kind, pairs, B, C, a, bb)
            else:
                x0, x1, f1 = x1, x2, f2
                x2 = x3 - g * (x3 - x0)
                f2 = _f2(x2, Ts, dy[c], rI[c], rf[c], pole, notch_c, has_notch, kind, pairs, B, C, a, bb)
        out[b] = min(f1, f2)
