"""Model uncertainty of an identified ARX model: parameter samples and perturbed modes (no simulator needed).

**Parameter covariance** (least-squares theory, Ljung 1999 eq. 9.18): for the regression
``w = Φ β + e`` of the estimation part with ``p`` parameters and ``n`` rows,

    cov(β̂) ≈ σ̂² (ΦᵀΦ)⁻¹,      σ̂² = ‖w − Φ β̂‖² / (n − p),

computed from the R factor of Φ (``ΦᵀΦ = RᵀR``), never by forming ΦᵀΦ. As MATLAB's ``rsample``
of an identified model, :func:`sample_parameters` draws β ~ N(β̂, cov) -- here with scrambled
Sobol' points (``scipy.stats.qmc.MultivariateNormalQMC``, seeded), whose sample covariance
converges faster than independent draws (O(log^p N / N) against O(N^-1/2)), so a few dozen
tuning plants already span the covariance. Noise-free data give σ̂² = 0 and every sample is β̂.

**Perturbed modes** (:func:`perturbed_modes`): each lightly damped pole pair of A (ζ < 0.1, as
the mode table) is moved to ω·(1 ± x) and ζ·y^(±1) -- four models, all modes moved together
(lower/higher frequency × less/more damping); B is kept (the input gain is what the data fix
best). The pair's quadratic factor of A(q⁻¹) is divided out and the moved one multiplied in.
"""

from __future__ import annotations

import numpy as np

from flexid.ident.arx import expand_integrators, is_lightly_damped


def parameter_covariance(phi: np.ndarray, residuals: np.ndarray) -> tuple[np.ndarray, float]:
    """``(σ̂² (ΦᵀΦ)⁻¹, σ̂²)`` of a least-squares regression (normalised units).

    Parameters
    ----------
    phi : ndarray (n, p)
        Regressor rows of the estimation part.
    residuals : ndarray (n,)
        Equation errors ``w − Φ β̂`` of the estimate.
    """
    from scipy.linalg import solve_triangular

    n, p = phi.shape
    sigma2 = float(residuals @ residuals) / max(n - p, 1)
    R = np.linalg.qr(phi, mode="r")
    try:
        Rinv = solve_triangular(R, np.eye(p))
        if not np.isfinite(Rinv).all():
            raise np.linalg.LinAlgError
        inv = Rinv @ Rinv.T
    except np.linalg.LinAlgError:  # rank-deficient regression: the pseudo-inverse
        inv = np.linalg.pinv(R.T @ R)
    cov = sigma2 * inv
    return 0.5 * (cov + cov.T), sigma2


def sample_parameters(theta: np.ndarray, cov: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` samples of β ~ N(θ, cov), shape (n, p): scrambled Sobol' normal points (seeded by ``rng``).

    The first ``n`` of the next power-of-two block of points are returned (Sobol' balance).
    """
    from scipy.stats.qmc import MultivariateNormalQMC

    theta = np.asarray(theta, dtype=float)
    if n < 1:
        return np.zeros((0, theta.size))
    # the root L with Lᵀ L = cov (symmetric eigen-decomposition, negative rounding clipped)
    w, v = np.linalg.eigh(np.asarray(cov, dtype=float))
    root = (v * np.sqrt(np.clip(w, 0.0, None))).T
    if not root.any():
        return np.tile(theta, (n, 1))
    draw = MultivariateNormalQMC(theta, cov_root=root, rng=rng)
    block = 1 << max(0, int(np.ceil(np.log2(n))))
    return draw.random(block)[:n]


def model_samples(a_prime: np.ndarray, b: np.ndarray, cov: np.ndarray, integrators: int, n: int,
                  rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` ARX models ``(a, b)`` (A with its integrators expanded) drawn about ``β̂ = [a', b]``."""
    a_prime, b = np.asarray(a_prime, dtype=float), np.asarray(b, dtype=float)
    na = a_prime.size
    draws = sample_parameters(np.concatenate([a_prime, b]), cov, n, rng)
    return [(expand_integrators(d[:na], integrators), d[na:].copy()) for d in draws]


def _pair_factor(z: complex) -> np.ndarray:
    """``1 − 2 Re z q⁻¹ + |z|² q⁻²`` (ascending powers of q⁻¹)."""
    return np.array([1.0, -2.0 * z.real, abs(z) ** 2])


def perturbed_modes(a: np.ndarray, b: np.ndarray, Ts: float, frequency_fraction: float,
                    damping_factor: float) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Four models ``(label, a, b)`` with every lightly damped mode moved (module docstring)."""
    a = np.asarray(a, dtype=float)
    A = np.concatenate([[1.0], a])
    poles = np.roots(A)
    pairs = []
    for z in poles[poles.imag > 0]:
        s = np.log(z) / Ts
        wn = abs(s)
        zeta = -s.real / wn if wn > 0 else 1.0
        if is_lightly_damped(float(s.imag / (2 * np.pi)), float(zeta)):
            pairs.append((z, wn, zeta))
    out = []
    for sf in (-1.0, 1.0):
        for sd in (-1.0, 1.0):
            Anew = A.copy()
            for z, wn, zeta in pairs:
                w2 = wn * (1.0 + sf * frequency_fraction)
                z2 = min(zeta * damping_factor ** sd, 0.99)
                moved = np.exp((-z2 * w2 + 1j * w2 * np.sqrt(1.0 - z2 * z2)) * Ts)
                # [1, a1 … an] ascending in q⁻¹ is descending in z: divide out the old pair, multiply in the new
                quotient, _ = np.polydiv(Anew, _pair_factor(z))
                Anew = np.convolve(quotient, _pair_factor(moved))
            label = f"f{'-' if sf < 0 else '+'}{100 * frequency_fraction:g}%,zeta{'/' if sd < 0 else '*'}{damping_factor:g}"
            out.append((label, Anew[1:].copy(), np.asarray(b, dtype=float).copy()))
    return out
