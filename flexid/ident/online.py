"""Online identification in the loop: recursive least squares, one sample at a time, with regularised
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
    """Recursive least squares with regularised exponential forgetting (eq. R1), one regressor at a time.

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
    noise_variance : float
        Initial σ² of the equation error (a running mean of the normalised a-priori residuals).
    """

    def __init__(self, theta, P, forgetting_factor: float = 1.0, max_covariance: float = np.inf,
                 noise_variance: float = 0.0):
        self.theta = np.array(theta, dtype=float)
        P = np.array(P, dtype=float)
        lam = float(forgetting_factor)
        if not 0.0 < lam <= 1.0:
            raise ValueError(f"forgetting_factor must be in (0, 1], got {lam!r}")
        if P.shape != (self.theta.size, self.theta.size):
            raise ValueError(f"P has shape {P.shape}, theta {self.theta.shape}")
        if not max_covariance > 0:
            raise ValueError(f"max_covariance must be > 0, got {max_covariance!r}")
        self.forgetting_factor = lam
        self.max_covariance = float(max_covariance)
        self.noise_variance = float(noise_variance)
        self.samples = 0
        R = np.linalg.inv(P)
        self.R = 0.5 * (R + R.T)  # the information P⁻¹
        self._prior = (1.0 - lam) / self.max_covariance if np.isfinite(self.max_covariance) else 0.0
        self._diag = np.diag_indices(self.theta.size)

    @property
    def P(self) -> np.ndarray:
        """The current covariance P = R⁻¹ (the parameter covariance is σ²P)."""
        return np.linalg.inv(self.R)

    def update(self, phi: np.ndarray, target: float) -> float:
        """One step of (R1); returns the a-priori residual ``w − φᵀθ``."""
        lam = self.forgetting_factor
        e = float(target - phi @ self.theta)
        R = self.R
        if lam < 1.0:
            R *= lam
            if self._prior:
                R[self._diag] += self._prior
        R += np.outer(phi, phi)
        g = np.linalg.solve(R, phi)  # = P_t φ, the gain of eq. 13
        self.theta = self.theta + g * e
        # residual variance: the normalised innovation e²/(1 + φᵀP_{t−1}φ/λ) = e²(1 − φᵀP_tφ) averaged
        # with memory 1/(1 − λ) (a plain running mean while fewer samples than that have been seen)
        rate = max(1.0 - lam, 1.0 / (self.samples + 1))
        self.noise_variance += rate * (e * e * (1.0 - float(phi @ g)) - self.noise_variance)
        self.samples += 1
        return e

    @classmethod
    def from_batch(cls, phi: np.ndarray, target: np.ndarray, forgetting_factor: float, **kw) -> "OnlineRls":
        """Start from the weighted least-squares solution of the rows ``phi`` (no prior): P = (Φᵀ W Φ)⁻¹.

        Continuing with :meth:`update` (``max_covariance = inf``) then gives, after every row, the weighted
        least squares of all rows so far with weights λ^(N−k) (exactly, up to rounding).
        """
        phi = np.asarray(phi, dtype=float)
        target = np.asarray(target, dtype=float)
        w = float(forgetting_factor) ** np.arange(phi.shape[0] - 1, -1, -1)
        info = phi.T @ (phi * w[:, None])
        P = np.linalg.inv(info)
        theta = P @ (phi.T @ (w * target))
        return cls(theta, 0.5 * (P + P.T), forgetting_factor, **kw)


@dataclass(frozen=True)
class ArxRegressor:
    """The regressor of the identified structure, kept up to date sample by sample.

    ``w = Δ^d y``; ``φ(t) = [−w(t−1) … −w(t−na), u(t−nk) … u(t−nk−nb+1)]``.
    """

    na: int
    nb: int
    nk: int = 1
    integrators: int = 0

    @property
    def size(self) -> int:
        return self.na + self.nb

    def history(self) -> "RegressorHistory":
        return RegressorHistory(self)


class RegressorHistory:
    """Past samples of ``y`` (for the differences), ``w`` and ``u`` (all zero: the loop starts at rest)."""

    def __init__(self, structure: ArxRegressor):
        self.s = structure
        self.y_past = np.zeros(structure.integrators)  # y(t−1), …, y(t−d)
        self.w_past = np.zeros(structure.na)  # w(t−1), …
        self.u_past = np.zeros(structure.nk + structure.nb)  # u(t−1)… u(t−nk−nb) (index 0 = u(t−1))

    def phi(self) -> np.ndarray:
        """φ(t) from the stored past."""
        s = self.s
        start = s.nk - 1 if s.nk >= 1 else 0
        return np.concatenate([-self.w_past, self.u_past[start : start + s.nb]])

    def difference(self, y: float) -> float:
        """``w(t) = Δ^d y(t)`` from y(t) and the stored past."""
        w = float(y)
        past = self.y_past
        # (1 − q⁻¹)^d as binomial coefficients
        coef = 1.0
        for i in range(1, self.s.integrators + 1):
            coef = -coef * (self.s.integrators - i + 1) / i
            w += coef * past[i - 1]
        return w

    def push(self, y: float, w: float, u: float) -> None:
        """Shift in the samples of time t (``u`` is the input applied at t)."""
        if self.y_past.size:
            self.y_past = np.concatenate([[y], self.y_past[:-1]])
        if self.w_past.size:
            self.w_past = np.concatenate([[w], self.w_past[:-1]])
        self.u_past = np.concatenate([[u], self.u_past[:-1]])


@dataclass(frozen=True)
class TrackedMode:
    """A mode of the running model: frequency (Hz), damping ratio, standard deviation of the frequency (Hz)."""

    frequency_hz: float
    damping_ratio: float
    std_hz: float


def modes_with_confidence(a_prime: np.ndarray, P_aa: np.ndarray, noise_variance: float, sample_time: float,
                          max_damping: float = 0.3) -> list[TrackedMode]:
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

    Returns
    -------
    list of TrackedMode
        One per conjugate pair (Im z > 0), ascending in frequency.
    """
    a = np.asarray(a_prime, dtype=float)
    n = a.size
    if n == 0:
        return []
    poly = np.concatenate([[1.0], a])
    z = np.roots(poly).astype(complex)
    z = z[z.imag > 1e-9]
    dpoly = np.polyder(poly)
    out = []
    for zi in z:
        s = np.log(zi)
        f = abs(s.imag) / (2 * np.pi * sample_time)
        zeta = float(-s.real / abs(s))
        if zeta > max_damping or f <= 0:
            continue
        dz = -(zi ** np.arange(n - 1, -1, -1)) / np.polyval(dpoly, zi)  # ∂z/∂a'_k, k = 1..n
        # f = arg(z)/(2πTs): ∂f/∂z along a real perturbation = Im(dz/z)/(2πTs)
        g = np.imag(dz / zi) / (2 * np.pi * sample_time)
        var = float(noise_variance * g @ P_aa @ g)
        out.append(TrackedMode(float(f), zeta, float(np.sqrt(max(var, 0.0)))))
    out.sort(key=lambda m: m.frequency_hz)
    return out


# --------------------------------------------------------------------------- the data prefilter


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
    """A cascade of second-order sections run one sample at a time (direct form II transposed)."""

    def __init__(self, sos: np.ndarray):
        self.sos = [tuple(float(v) for v in row) for row in np.atleast_2d(sos)]
        self.state = [[0.0, 0.0] for _ in self.sos]

    def __call__(self, x: float) -> float:
        for (b0, b1, b2, _, a1, a2), st in zip(self.sos, self.state):
            y = b0 * x + st[0]
            st[0] = b1 * x - a1 * y + st[1]
            st[1] = b2 * x - a2 * y
            x = y
        return x
