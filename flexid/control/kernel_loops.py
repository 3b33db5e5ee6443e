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
# run over each scenario's rows with its r, d and target as scalars.
@helper
def sample_rows(k, y, S, rr, dd, dr, dy, kiT, k2, cr, pole, xi, eta, n1, n2, notch, has_notch, target, final, band,
                out, last, finite, v, Y, U, record):
    """Sample ``k`` of every row, given ``y``: the notch (``y_f``), ``u = ξ − k2 η + dr r − dy y_f``,
    the sums and extremes of the measures, the plant input ``v = u + d`` and the controller's
    update ``ξ⁺ = ξ + kiT (r − y_f)``, ``η⁺ = pole η + cr r − y_f``.

    One pass over the rows (each row's operations in the order of the loop body; nothing is summed
    across rows): a pass per operation cost more in loop overhead on 30-60 rows than the
    arithmetic itself (docs/performance.md).
    """
    a11, a12, c1, c2, dn = notch[0], notch[1], notch[2], notch[3], notch[4]
    sq, ab, kab, max_s, e0, e1, end_err, max_u = out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7]
    P = y.size // S
    fk = float(k)
    first = k == 0
    for sc in range(S):
        r = rr[sc, k]
        d = dd[sc, k]
        tg = target[sc]
        c = cr * r
        for i in range(sc * P, (sc + 1) * P):
            yi = y[i]
            if has_notch:
                f = c1 * n1[i] + c2 * n2[i] + dn * yi
                t = a11 * n1[i] + a12 * n2[i] + yi
                n2[i] = n1[i]
                n1[i] = t
                yf = f
            else:
                yf = yi
            ui = xi[i] - k2[i] * eta[i] + dr[i] * r - dy[i] * yf
            if record:
                Y[i, k] = yi
                U[i, k] = ui
            # the error e = target − y: Σ e², Σ |e|, Σ k |e|
            e = tg - yi
            sq[i] += e * e
            ae = abs(e)
            ab[i] += ae
            kab[i] += fk * ae
            finite[i] = finite[i] & (yi - yi == 0.0) & (ui - ui == 0.0)
            # y/final: its largest value, and the last sample outside the band (with the next one's error)
            s = yi / final[i]
            max_s[i] = s if (first | (s > max_s[i])) else max_s[i]
            err = abs(s - 1.0)
            o = err > band
            e1[i] = err if (o | (last[i] == k - 1)) else e1[i]
            e0[i] = err if o else e0[i]
            last[i] = k if o else last[i]
            end_err[i] = err
            au = abs(ui)
            max_u[i] = au if (first | (au > max_u[i])) else max_u[i]
            v[i] = ui + d
            xi[i] += kiT[i] * (r - yf)
            eta[i] = pole * eta[i] + c - yf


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
    v = np.zeros(rows)
    for k in range(K):
        sample_rows(k, y, S, rr, dd, dr, dy, kiT, k2, cr, pole, xi, eta, n1, n2, notch, has_notch, target, final, band,
                    out, last, finite, v, Y, U, record)
        yn[:] = 0.0
        # x⁺ = Λ x + B v block by block, and y⁺ = C x⁺ accumulated in the same pass
        for j in range(m):
            a00, a01, a10, a11 = pairs[j, 0, 0], pairs[j, 0, 1], pairs[j, 1, 0], pairs[j, 1, 1]
            b0, b1 = B[2 * j], B[2 * j + 1]
            c0, c1 = C[2 * j], C[2 * j + 1]
            block_step(x0[j], x1[j], v, yn, a00, a01, a10, a11, b0, b1, c0, c1)
        for j in range(nd):  # the dense remainder (none for a modal plant)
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
        y, yn = yn, y


@helper
def axpy(y, a, x):
    for i in range(y.size):
        y[i] += a * x[i]


@helper
def axpy4(y, a0, x0, a1, x1, a2, x2, a3, x3):
    """Four :func:`axpy` in one pass, in their order (the same sums, a quarter of the passes)."""
    for i in range(y.size):
        y[i] = y[i] + a0 * x0[i] + a1 * x1[i] + a2 * x2[i] + a3 * x3[i]


@helper
def history_sum(y, c, h, k, sign):
    """``y += Σ_j (sign c_j) h[(k − 1 − j) mod n]`` over the circular history ``h`` (n, rows), j in order."""
    n = c.size
    j = 0
    while j + 4 <= n:
        axpy4(y, sign * c[j], h[(k - 1 - j) % n], sign * c[j + 1], h[(k - 2 - j) % n],
              sign * c[j + 2], h[(k - 3 - j) % n], sign * c[j + 3], h[(k - 4 - j) % n])
        j += 4
    while j < n:
        axpy(y, sign * c[j], h[(k - 1 - j) % n])
        j += 1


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
    v = np.zeros(rows)
    for k in range(K):
        y[:] = 0.0
        history_sum(y, a, yh, k, -1.0)
        history_sum(y, b, vh, k, 1.0)
        sample_rows(k, y, S, rr, dd, dr, dy, kiT, k2, cr, pole, xi, eta, n1, n2, notch, has_notch, target, final, band,
                    out, last, finite, v, Y, U, record)
        if na:
            h = k % na
            for i in range(rows):
                yh[h, i] = y[i]
        if nb:
            h = k % nb
            for i in range(rows):
                vh[h, i] = v[i]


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

    One pass along the contour computes ``f`` and counts the turns and crossings (the previous
    point's ``f`` kept in registers), then two over ``|f|²`` find its least value and local minima.
    """
    nplants = H.shape[0]
    W = H.shape[2]
    P = dy.size
    f2 = np.empty(W)
    for i in range(nplants):
        hr0, hi0, hr1, hi1, hr2, hi2 = H[i, 0], H[i, 1], H[i, 2], H[i, 3], H[i, 4], H[i, 5]
        for c in range(P):
            a, b, e = dy[c], rI[c], rf[c]
            turn = 0
            cross = 0
            xp = 1.0 + a * hr0[0] + b * hr1[0] + e * hr2[0]  # f at the previous point
            yp = a * hi0[0] + b * hi1[0] + e * hi2[0]
            f2[0] = xp * xp + yp * yp
            x0, y0 = xp, yp
            y1 = 0.0
            ym = yp  # Im f two points back
            for k in range(1, W):
                x = 1.0 + a * hr0[k] + b * hr1[k] + e * hr2[k]
                y = a * hi0[k] + b * hi1[k] + e * hi2[k]
                f2[k] = x * x + y * y
                turn += x * xp + y * yp <= 0.0
                neg = xp < 0.0
                cross += neg and yp > 0.0 and y < 0.0
                cross -= neg and yp < 0.0 and y > 0.0
                turn += k > 1 and neg and yp == 0.0  # exactly on the negative real axis: not counted
                if k == 1:
                    y1 = y
                ym = yp
                xp, yp = x, y
            m = np.inf
            for k in range(gstart, W):
                if f2[k] < m:
                    m = f2[k]
            minf2[i, c] = m
            # the ends are real: take the sign of Im from the neighbour
            s0 = y1 if y0 == 0.0 else y0
            s1 = ym if yp == 0.0 else yp
            t0 = 0.0 if x0 > 0.0 else (1.0 if s0 >= 0.0 else -1.0)
            t1 = 0.0 if xp > 0.0 else (1.0 if s1 >= 0.0 else -1.0)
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
