"""Online identification in the loop: recursive least squares, a block of samples at a time, with regularised
exponential forgetting, on the ARX structure identify selected (built-in integrators), and the modes of
the running model with a confidence from P.

Pure numerical core: numpy only, no file I/O, no config objects.

**The estimator**, in information form (R = P⁻¹), with the a-priori residual ``e``::

    e = w(t) − φᵀθ,   R ← λR + (1 − λ)R∞ + φφᵀ,   θ ← θ + R⁻¹φ e                              (R1)

on the structure of ``docs/contract.md`` §4: ``w = Δ^d y`` (``d`` built-in integrators),
``φ(t) = [−w(t−1) … −w(t−na'), u(t−nk) … u(t−nk−nb+1)]``, ``θ = [a'1 … a'_na', b_0 … b_{nb−1}]``.
With ``R∞ = 0`` this is exactly the paper's RLS with forgetting factor λ (eqs. 12–14 in the form
``K = Pφ/(λ + φᵀPφ)``, ``P ← (P − KφᵀP)/λ``): θ_N minimises ``Σ_k λ^{N−k}(w_k − φ_kᵀθ)²`` plus the
decaying prior ``λ^N (θ − θ_0)ᵀR_0(θ − θ_0)``.

**Which variant and why: regularised (stabilised) forgetting** (Kulhavý & Zarrop 1993; Milek &
Kraus 1995), with the prior information ``R∞ = I/p_max`` centred on the running estimate. Plain
exponential forgetting multiplies the information by λ every sample; in directions the data do not
excite nothing restores it, so P grows as λ^−t (60 s at rest at 4 ms and λ = 0.995: e^75) and the
first data afterwards throw θ about (covariance windup). Here the information in every direction
decays towards ``R∞`` instead of 0: ``R_t ≥ (1 − λ^t) R∞``, so ``P_t ≤ p_max I/(1 − λ^t)`` for any
length of rest, and θ moves only by ``R⁻¹φe`` with bounded R⁻¹. In the directions the data excite
(information ≫ 1/p_max) it is plain exponential forgetting, which is what tracking needs. Two simpler
remedies were tried on the adapt scenario and rejected: a limit on tr P (forgetting suspended above
it) stops forgetting in *all* directions as soon as the unexcited ones reach the limit, and the
tracked mode then did not move at all after a 40 g pickup (13.25 → 13.14 Hz in 40 s); directional
forgetting (only along φ) would do as well here but is no longer a weighted least squares at all.

**Confidence of a mode** (:func:`modes_with_confidence`): a pole ``z`` of ``A'(z)`` moves with the
coefficients as ``∂z/∂a'_k = −z^{n−k}/A''(z)`` (``A''`` the derivative of the monic polynomial
``zⁿ + a'_1 z^{n−1} + …``), so with the parameter covariance ``σ² P`` (σ² the running residual
variance) the frequency ``f = |arg z|/(2πTs)`` has the first-order standard deviation
``σ_f = sqrt(σ² gᵀ P_aa g)``, ``g = ∂f/∂a'`` (delta method).

**Prefilter** (:func:`butterworth_lowpass`, :class:`SosFilter`): ``A'(q)(Lw) = B(q)(Lu) + Le`` holds
for any filter L applied to w and u alike, with the same parameters; a low-pass L weights the fit
towards the band of the modes, away from Δ²'s noise gain near Nyquist (Ljung 1999, §14.4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class OnlineRls:
    """Recursive least squares with regularised exponential forgetting (eq. R1), a block of regressors at a time.

    Parameters
    ----------
    theta : ndarray (p,)
        Initial estimate θ(0).
    P : ndarray (p, p)
        Initial covariance P(0) = R(0)⁻¹ (symmetric positive definite; the parameter covariance is σ²P).
    forgetting_factor : float
        λ in (0, 1]; memory about 1/(1 − λ) samples.
    max_covariance : float
        p_max: the prior information is ``R∞ = I/p_max``, which bounds P by ``p_max/(1 − λ^t)``;
        ``inf``: plain exponential forgetting (R∞ = 0).
    """

    def __init__(self, theta, P, forgetting_factor: float = 1.0, max_covariance: float = np.inf):
        self.theta = np.array(theta, dtype=float)
        P = np.array(P, dtype=float)
        lam = float(forgetting_factor)
        self.forgetting_factor = lam
        self.max_covariance = float(max_covariance)
        self.noise_variance = 0.0  # σ² of the equation error: the first block sets it (update_block)
        self.samples = 0
        self.P = 0.5 * (P + P.T)
        self._R = None  # R = P⁻¹ as the last block left it (None: take it from P)
        self._prior = (1.0 - lam) / self.max_covariance if np.isfinite(self.max_covariance) else 0.0

    def update_block(self, phi: np.ndarray, target: np.ndarray) -> np.ndarray:
        """``M`` rows at once, in information form; returns the residuals ``w − Φθ`` at the block's start.

        ``R ← λ^M R + Φᵀ W Φ + c I``, ``θ ← θ + R⁻¹ Φᵀ W (w − Φθ)`` with ``W = diag(λ^{M−1−i})`` and ``c``
        the prior information the M samples add (eq. R1, centred on the running estimate, so it only
        enters R). Without the prior (``max_covariance = inf``) θ is the exponentially weighted least squares
        of all rows so far, as M rank-one updates of eqs. 12–14 would give, at the cost of two p×p
        factorisations per block (one, when the previous block's R is kept). R is inverted in Jacobi-scaled
        form (its diagonal spans ~10 decades here: Δ²y-rows ~1e-4, u-rows ~1).
        """
        phi = np.asarray(phi, dtype=float)
        target = np.asarray(target, dtype=float)
        M = target.size
        if M == 0:
            return target
        lam = self.forgetting_factor
        lm = lam**M
        w = lam ** np.arange(M - 1, -1, -1.0)
        e = target - phi @ self.theta
        kept = self._R is not None and self._R[1] is self.P  # (R, the P it belongs to): a P set from outside is not
        R = (self._R[0] if kept else _inverse_spd(self.P)) * lm + phi.T @ (phi * w[:, None])
        if self._prior:
            R[np.diag_indices_from(R)] += self._prior * (1.0 - lm) / (1.0 - lam)
        P = _inverse_spd(R)
        self.theta = self.theta + P @ (phi.T @ (w * e))
        self.P = P
        self._R = (R, P)  # the next block starts from it (one factorisation per block, not two)
        # residual variance with memory 1/(1 − λ): the mean square of the block's residuals after the
        # update (the a-priori ones of a block just after a plant change measure the change, not the noise)
        post = target - phi @ self.theta
        rate = max(1.0 - lm, M / (self.samples + M))
        self.noise_variance += rate * (float(np.mean(post * post)) - self.noise_variance)
        self.samples += M
        return e


def _inverse_spd(A: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive definite matrix through its Jacobi scaling ``D A D``, symmetric."""
    d = 1.0 / np.sqrt(np.abs(np.diag(A)))
    inv = np.linalg.inv(A * d[:, None] * d[None, :]) * d[:, None] * d[None, :]
    return 0.5 * (inv + inv.T)


@dataclass(frozen=True)
class ArxRegressor:
    """The regressor of the identified structure.

    ``w = Δ^d y``; ``φ(t) = [−w(t−1) … −w(t−na), u(t−nk) … u(t−nk−nb+1)]``.
    """

    na: int
    nb: int
    nk: int = 1
    integrators: int = 0


@dataclass(frozen=True)
class TrackedMode:
    """A mode of the running model: frequency (Hz), damping ratio, standard deviation of the frequency (Hz)."""

    frequency_hz: float
    damping_ratio: float
    std_hz: float


def modes_with_confidence(a_prime: np.ndarray, P_aa: np.ndarray, noise_variance: float, sample_time: float,
                          max_damping: float = 0.3, near: float | None = None,
                          band: float = np.inf) -> list[TrackedMode]:
    """The lightly damped oscillatory modes of ``A'(z)`` with first-order frequency uncertainty.

    Parameters
    ----------
    a_prime : ndarray (n,)
        a'_1..a'_n of ``A'(z) = zⁿ + a'_1 z^{n−1} + … + a'_n``.
    P_aa : ndarray (n, n)
        The block of P on those coefficients (the covariance is ``noise_variance · P_aa``).
    noise_variance : float
        σ² of the equation error.
    sample_time : float
        Ts, s.
    max_damping : float
        Modes with ζ above this are left out.
    near, band : float, optional
        Only the mode nearest ``near`` Hz within ``band · near`` (at most one; none if none is there).

    Returns
    -------
    list of TrackedMode
        One per conjugate pair (Im z > 0), ascending in frequency.
    """
    a = np.asarray(a_prime, dtype=float)
    n = a.size
    poly = np.concatenate([[1.0], a])
    z = np.roots(poly).astype(complex)
    z = z[z.imag > 1e-9]
    s = np.log(z)
    f = np.abs(s.imag) / (2 * np.pi * sample_time)
    zeta = -s.real / np.abs(s)
    keep = (zeta <= max_damping) & (f > 0)
    if near is not None:
        keep &= np.abs(f - near) <= band * near
        if keep.any():
            i = int(np.argmin(np.where(keep, np.abs(f - near), np.inf)))
            keep = np.zeros_like(keep)
            keep[i] = True
    z, f, zeta = z[keep], f[keep], zeta[keep]
    dpoly = np.polyder(poly)
    # ∂z/∂a'_k = −z^{n−k}/A''(z), k = 1..n; f = arg(z)/(2πTs): ∂f/∂a'_k = Im(∂z/∂a'_k / z)/(2πTs)
    powers = z[:, None] ** np.arange(n - 1, -1, -1)[None, :]
    dz = -powers / np.polyval(dpoly, z)[:, None]
    g = np.imag(dz / z[:, None]) / (2 * np.pi * sample_time)
    var = noise_variance * np.einsum("mi,ij,mj->m", g, P_aa, g)
    modes = [TrackedMode(float(fi), float(zi), float(np.sqrt(max(vi, 0.0)))) for fi, zi, vi in zip(f, zeta, var)]
    return sorted(modes, key=lambda m: m.frequency_hz)


# --------------------------------------------------------------------------- the data prefilter


def butterworth_highpass(order: int, cutoff_hz: float, sample_time: float) -> np.ndarray:
    """Digital Butterworth high-pass as second-order sections (bilinear, pre-warped), unit gain at Nyquist.

    The analog high-pass ``s → ω_c²/s`` of the prototype has the same poles on the circle of radius ω_c,
    so the sections are those of :func:`butterworth_lowpass` with the double zero moved to z = 1.
    """
    sos = butterworth_lowpass(order, cutoff_hz, sample_time)
    for row in sos:
        a1, a2 = row[4], row[5]
        g = (1.0 - a1 + a2) / 4.0
        row[:3] = (g, -2.0 * g, g)
    return sos


def butterworth_lowpass(order: int, cutoff_hz: float, sample_time: float) -> np.ndarray:
    """Digital Butterworth low-pass as second-order sections ``[b0, b1, b2, 1, a1, a2]`` (bilinear, pre-warped).

    The analog prototype's poles ``s_k = ω_c e^{jπ(2k + n − 1)/(2n)}`` (ω_c pre-warped,
    ``ω_c = (2/Ts) tan(π f_c Ts)``) are mapped pairwise by ``z = (1 + sTs/2)/(1 − sTs/2)``; each section
    has its zeros at z = −1 and unit gain at DC. ``order`` must be even.
    """
    n = int(order)
    if n < 2 or n % 2:
        raise ValueError(f"order must be an even number ≥ 2, got {order!r}")
    if not 0 < cutoff_hz < 0.5 / sample_time:
        raise ValueError(f"cutoff {cutoff_hz!r} Hz must be in (0, Nyquist = {0.5 / sample_time:g} Hz)")
    k = 2.0 / sample_time
    wc = k * np.tan(np.pi * cutoff_hz * sample_time)
    sos = []
    for i in range(n // 2):
        s = wc * np.exp(1j * np.pi * (2 * i + n + 1) / (2 * n))  # upper-half-plane pole of a conjugate pair
        z = (k + s) / (k - s)
        a1, a2 = -2.0 * z.real, abs(z) ** 2
        g = (1.0 + a1 + a2) / 4.0  # DC gain 1 with the double zero at z = −1
        sos.append([g, 2 * g, g, 1.0, a1, a2])
    return np.array(sos)


class SosFilter:
    """A cascade of second-order sections run one sample at a time, on one or several signals at once.

    Realised as one state space (each section in direct form II transposed, sections in series), so a
    sample of ``m`` signals is two small matrix products: ``y = C x + D v``, ``x ← A x + B v``.
    """

    def __init__(self, sos: np.ndarray, signals: int = 1):
        sos = np.atleast_2d(np.asarray(sos, dtype=float))
        n = 2 * sos.shape[0]
        A, B, C, D = np.zeros((n, n)), np.zeros(n), np.zeros(n), 1.0
        for k, (b0, b1, b2, _, a1, a2) in enumerate(sos):
            # section k: y = b0 v + s1; s1 ← b1 v − a1 y + s2; s2 ← b2 v − a2 y, its input v = the cascade so far
            i = 2 * k
            Ak = np.array([[-a1, 1.0], [-a2, 0.0]])
            Bk = np.array([b1 - a1 * b0, b2 - a2 * b0])
            # the cascade so far: v = C x_prev + D u; this section's output y = b0 v + x_i
            A[i : i + 2, :i] = np.outer(Bk, C[:i])
            A[i : i + 2, i : i + 2] = Ak
            B[i : i + 2] = Bk * D
            C = b0 * C
            C[i] = 1.0
            D = b0 * D
        self.A, self.B, self.C, self.D = A, B, C, float(D)
        self.x = np.zeros((n, signals)) if signals > 1 else np.zeros(n)

    def __call__(self, v):
        """Filter one sample (a float, or an array of ``signals`` values)."""
        y = self.C @ self.x + self.D * v
        if self.x.ndim == 2:
            self.x = self.A @ self.x + np.outer(self.B, v)
        else:
            self.x = self.A @ self.x + self.B * v
        return y


class BlockRegressor:
    """The regression rows (Φ, w) of blocks of samples: differencing, the prefilter and the lagged rows at once.

    Feed it the measured ``y`` and the plant input ``u`` of consecutive blocks (the loop starts at rest);
    :meth:`rows` returns the regressor of each sample of ``Δ^d y`` and ``u``, each through :class:`SosFilter`.
    The prefilter over a block of M samples is its lifted form ``Y = O x₀ + T V``, ``x_M = A^M x₀ + Γ V``
    (precomputed for ``block``; another length runs the filter per sample).
    """

    def __init__(self, structure: ArxRegressor, block: int, prefilter: np.ndarray | None = None):
        self.s = structure
        self.block = int(block)
        self.y_tail = np.zeros(structure.integrators)
        self.w_tail = np.zeros(structure.na)
        self.u_tail = np.zeros(structure.nk + structure.nb - 1)
        self.filter = None if prefilter is None else SosFilter(prefilter, signals=2)
        if self.filter is not None:
            A, B, C, D = self.filter.A, self.filter.B, self.filter.C, self.filter.D
            n, M = A.shape[0], self.block
            O = np.empty((M, n))
            h = np.empty(M)  # impulse response: h_0 = D, h_k = C A^{k−1} B
            h[0] = D
            G = np.empty((n, M))  # column i: A^{M−1−i} B
            Ak = np.eye(n)  # A^k
            for k in range(M):
                O[k] = C @ Ak
                G[:, M - 1 - k] = Ak @ B
                if k + 1 < M:
                    h[k + 1] = C @ Ak @ B
                Ak = A @ Ak
            lag = np.subtract.outer(np.arange(M), np.arange(M))
            T = np.where(lag >= 0, h[lag], 0.0)  # T[k, j] = h[k − j]: the lower-triangular Toeplitz matrix
            self._lifted = (O, T, Ak, G)

    def _filtered(self, V: np.ndarray) -> np.ndarray:
        if self.filter is None:
            return V
        if V.shape[0] == self.block:
            O, T, AM, G = self._lifted
            X = self.filter.x
            Y = O @ X + T @ V
            self.filter.x = AM @ X + G @ V
            return Y
        return np.array([self.filter(v) for v in V]).reshape(V.shape)

    def rows(self, y: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Φ, w)`` of the samples ``y``, ``u`` (1-D, one block), row i = time i of the block."""
        from numpy.lib.stride_tricks import sliding_window_view

        s = self.s
        y = np.asarray(y, dtype=float)
        M = y.size
        w = np.diff(np.concatenate([self.y_tail, y]), n=s.integrators) if s.integrators else y.copy()
        if s.integrators:
            self.y_tail = np.concatenate([self.y_tail, y])[-s.integrators:]
        V = self._filtered(np.column_stack([w, np.asarray(u, dtype=float)]))
        wf, uf = V[:, 0], V[:, 1]
        wcat = np.concatenate([self.w_tail, wf])
        ucat = np.concatenate([self.u_tail, uf])
        phi = np.empty((M, s.na + s.nb))
        if s.na:
            phi[:, : s.na] = -sliding_window_view(wcat[:-1], s.na)[:, ::-1]
            self.w_tail = wcat[-s.na:]
        if s.nb:
            phi[:, s.na :] = sliding_window_view(ucat[: M + s.nb - 1], s.nb)[:, ::-1]
        if self.u_tail.size:
            self.u_tail = ucat[-self.u_tail.size:]
        return phi, wf
