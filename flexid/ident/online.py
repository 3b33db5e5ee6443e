"""Online identification in the loop: recursive least squares, one sample at a time, with forgetting and a
covariance limit, on the ARX structure identify selected (built-in integrators), and the modes of the
running model with a confidence from P.

Pure numerical core: numpy only, no file I/O, no config objects.

**The estimator** (eqs. 12–14 of the paper in their standard form, with a forgetting factor)::

    e = w(t) − φᵀθ,   K = Pφ/(λ + φᵀPφ),   θ ← θ + K e,   P ← (P − KφᵀP)/λ_t          (R1)

on the structure of ``docs/contract.md`` §4: ``w = Δ^d y`` (``d`` built-in integrators),
``φ(t) = [−w(t−1) … −w(t−na'), u(t−nk) … u(t−nk−nb+1)]``, ``θ = [a'1 … a'_na', b_0 … b_{nb−1}]``.

**Which variant and why: exponential forgetting with a covariance (trace) limit.** Plain exponential
forgetting (λ_t = λ < 1) divides P by λ every sample; without excitation (the arm at rest, φ ≈ 0)
nothing reduces it again, so P grows as λ^−t — 15 000 samples at 4 ms and λ = 0.999 give e^15 — and
the first burst of data afterwards throws θ about (covariance windup). Here the forgetting is
switched off whenever it would take the trace of P above ``trace_limit``::

    λ_t = λ   if tr(P − KφᵀP)/λ ≤ trace_limit,   else 1                                       (R2)

(Fortescue/Åström-style covariance limiting). Two reasons for this choice over directional or
regularised (EFRA) forgetting: (i) while the data excite the loop the trace stays below the limit and
(R1) is *exactly* exponentially weighted least squares, ``θ_N = argmin Σ_k λ^{N−k}(w_k − φ_kᵀθ)²``
plus the decaying prior, which is what the tracking bound and the test against batch weighted
least squares rely on; (ii) at rest P is non-increasing once at the limit (λ_t = 1 makes (R1)
plain RLS, ``P⁺ ≼ P``), so P and θ stay bounded for any length of rest. The price: at the limit,
forgetting stops in the excited directions too, so tracking resumes only when excitation brings the
trace down again (one manoeuvre, in the adapt scenario).

**Confidence of a mode** (:func:`modes_with_confidence`): a pole ``z`` of ``A'(z)`` moves with the
coefficients as ``∂z/∂a'_k = −z^{n−k}/A''(z)`` (``A''`` the derivative of the monic polynomial
``zⁿ + a'_1 z^{n−1} + …``), so with the parameter covariance ``σ² P`` (σ² the running residual
variance) the frequency ``f = |arg z|/(2πTs)`` has the first-order standard deviation
``σ_f = sqrt(σ² gᵀ P_aa g)``, ``g = ∂f/∂a'`` (delta method).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class OnlineRls:
    """Recursive least squares with forgetting and a covariance limit, updated one regressor at a time.

    Parameters
    ----------
    theta : ndarray (p,)
        Initial estimate θ(0).
    P : ndarray (p, p)
        Initial covariance P(0) (symmetric positive definite; the parameter covariance is σ²P).
    forgetting_factor : float
        λ in (0, 1]; memory about 1/(1 − λ) samples.
    trace_limit : float
        Forgetting is suspended whenever it would take tr P above this (eq. R2); ``inf``: plain
        exponential forgetting.
    noise_variance : float
        Initial σ² of the equation error (updated with the same forgetting, a priori residuals).
    """

    theta: np.ndarray
    P: np.ndarray
    forgetting_factor: float = 1.0
    trace_limit: float = np.inf
    noise_variance: float = 0.0
    #: samples seen, and how many of them forgot (λ_t = λ < 1)
    samples: int = 0
    forgot: int = 0

    def __post_init__(self) -> None:
        self.theta = np.array(self.theta, dtype=float)
        self.P = np.array(self.P, dtype=float)
        lam = float(self.forgetting_factor)
        if not 0.0 < lam <= 1.0:
            raise ValueError(f"forgetting_factor must be in (0, 1], got {lam!r}")
        if self.P.shape != (self.theta.size, self.theta.size):
            raise ValueError(f"P has shape {self.P.shape}, theta {self.theta.shape}")

    def update(self, phi: np.ndarray, target: float) -> float:
        """One step of (R1)–(R2); returns the a-priori residual ``w − φᵀθ``."""
        P = self.P
        Pphi = P @ phi
        quad = float(phi @ Pphi)
        e = float(target - phi @ self.theta)
        lam = self.forgetting_factor
        if lam < 1.0:
            # tr(P − PφφᵀP/(λ + φᵀPφ))/λ without forming the matrix first
            if (np.trace(P) - (Pphi @ Pphi) / (lam + quad)) / lam > self.trace_limit:
                lam = 1.0  # (R2): forgetting suspended for this sample
            else:
                self.forgot += 1
        denom = lam + quad
        K = Pphi / denom
        self.theta = self.theta + K * e
        P = (P - np.outer(K, Pphi)) / lam
        self.P = 0.5 * (P + P.T)  # keep it symmetric against rounding
        # residual variance: the normalised innovation e²/(1 + φᵀPφ/λ) averaged with memory
        # 1/(1 − λ) (a plain running mean while fewer samples than that have been seen)
        rate = max(1.0 - self.forgetting_factor, 1.0 / (self.samples + 1))
        self.noise_variance += rate * (e * e * lam / denom - self.noise_variance)
        self.samples += 1
        return e

    @classmethod
    def from_batch(cls, phi: np.ndarray, target: np.ndarray, forgetting_factor: float, **kw) -> "OnlineRls":
        """Start from the weighted least-squares solution of the rows ``phi`` (no prior): P = (Φᵀ W Φ)⁻¹.

        Continuing with :meth:`update` then gives, after every row, the weighted least squares of all
        rows so far with weights λ^(N−k) (exactly, up to rounding).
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
