"""The numba loops of :mod:`flexid.control.kernel` (imported by it on first use only: this module
imports numba, which the rest of flexid never needs). See that module for what they compute.
"""

import numba
import numpy as np

jit = numba.njit(cache=True, nogil=True, error_model="numpy")


@jit
def controller_out(y, k, scen, rr, dr, dy, k2, xi, eta, n1, n2, notch, has_notch, yf, u):
    a11, a12, c1, c2, dn = notch[0], notch[1], notch[2], notch[3], notch[4]
    for i in range(y.size):
        if has_notch:
            f = c1 * n1[i] + c2 * n2[i] + dn * y[i]
            t = a11 * n1[i] + a12 * n2[i] + y[i]
            n2[i] = n1[i]
            n1[i] = t
            yf[i] = f
        else:
            yf[i] = y[i]
        u[i] = xi[i] - k2[i] * eta[i] + dr[i] * rr[scen[i], k] - dy[i] * yf[i]


@jit
def controller_update(k, scen, rr, kiT, cr, pole, xi, eta, yf):
    for i in range(xi.size):
        r = rr[scen[i], k]
        xi[i] += kiT[i] * (r - yf[i])
        eta[i] = pole * eta[i] + cr * r - yf[i]


@jit
def measure(k, y, u, scen, target, final, band, out, last, finite, Y, U, record):
    sq, ab, kab, max_s, e0, e1, end_err, max_u = out
    for i in range(y.size):
        yi, ui = y[i], u[i]
        if record:
            Y[i, k] = yi
            U[i, k] = ui
        if not (np.isfinite(yi) and np.isfinite(ui)):
            finite[i] = False
        e = target[scen[i]] - yi
        sq[i] += e * e
        ae = abs(e)
        ab[i] += ae
        kab[i] += k * ae
        s = yi / final[i]
        if s > max_s[i] or k == 0:
            max_s[i] = s
        err = abs(s - 1.0)
        if err > band:
            last[i] = k
            e0[i] = err
            e1[i] = err
        elif last[i] == k - 1:
            e1[i] = err
        end_err[i] = err
        au = abs(ui)
        if au > max_u[i] or k == 0:
            max_u[i] = au


@jit
def run_block(pairs, dense, B, C, K, rows, scen, rr, dd, dr, dy, kiT, k2, cr, pole, notch, has_notch,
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
    y = np.zeros(rows)
    yf = np.zeros(rows)
    u = np.zeros(rows)
    v = np.zeros(rows)
    for k in range(K):
        y[:] = 0.0
        for j in range(m):
            c0, c1 = C[2 * j], C[2 * j + 1]
            for i in range(rows):
                y[i] += c0 * x0[j, i] + c1 * x1[j, i]
        for j in range(nd):
            cj = C[2 * m + j]
            for i in range(rows):
                y[i] += cj * xd[j, i]
        controller_out(y, k, scen, rr, dr, dy, k2, xi, eta, n1, n2, notch, has_notch, yf, u)
        measure(k, y, u, scen, target, final, band, out, last, finite, Y, U, record)
        for i in range(rows):
            v[i] = u[i] + dd[scen[i], k]
        for j in range(m):
            a00, a01, a10, a11 = pairs[j, 0, 0], pairs[j, 0, 1], pairs[j, 1, 0], pairs[j, 1, 1]
            b0, b1 = B[2 * j], B[2 * j + 1]
            for i in range(rows):
                z0, z1 = x0[j, i], x1[j, i]
                x0[j, i] = a00 * z0 + a01 * z1 + b0 * v[i]
                x1[j, i] = a10 * z0 + a11 * z1 + b1 * v[i]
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
                for i in range(rows):
                    xd[j, i] = xt[j, i]
        controller_update(k, scen, rr, kiT, cr, pole, xi, eta, yf)


@jit
def run_arx(a, b, K, rows, scen, rr, dd, dr, dy, kiT, k2, cr, pole, notch, has_notch,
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
            aj = -a[j]
            h = (k - 1 - j) % na
            for i in range(rows):
                y[i] += aj * yh[h, i]
        for j in range(nb):
            bj = b[j]
            h = (k - 1 - j) % nb
            for i in range(rows):
                y[i] += bj * vh[h, i]
        controller_out(y, k, scen, rr, dr, dy, k2, xi, eta, n1, n2, notch, has_notch, yf, u)
        measure(k, y, u, scen, target, final, band, out, last, finite, Y, U, record)
        if na:
            h = k % na
            for i in range(rows):
                yh[h, i] = y[i]
        if nb:
            h = k % nb
            for i in range(rows):
                vh[h, i] = u[i] + dd[scen[i], k]
        controller_update(k, scen, rr, kiT, cr, pole, xi, eta, yf)
