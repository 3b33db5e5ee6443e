"""ARX models estimated by recursive least squares (paper Sec. 2.2, docs/contract.md §4).

Pure numerical core: numpy/scipy only, no file I/O, no config objects.

Model (paper eqs. 3–7, with nk = 1 and b0 = 0)::

    A(q) y(t) = B(q) u(t) + e(t)
    y(t) = -a1 y(t-1) - ... - a_na y(t-na) + b1 u(t-1) + ... + b_nb u(t-nb) + e(t)

so the regressor is φ(t) = [-y(t-1) ... -y(t-na), u(t-nk) ... u(t-nk-nb+1)] (the paper's
eq. 9 prints ``y(t+1)``, a typo) and β = [a1..a_na, b1..b_nb] (eq. 10). As a transfer
function in z⁻¹: ``num = [0]*nk + [b1..b_nb]``, ``den = [1, a1..a_na]``.

The RLS estimate of eqs. 12–14 (standard form with forgetting factor γ, docs/contract.md §4)

    K = P φ / (γ + φᵀ P φ);   β ← β + K (y − φᵀ β);   P ← (P − K φᵀ P) / γ

is, in exact arithmetic, the minimiser of the exponentially weighted, regularised
least-squares cost (Ljung 1999, §11.2)

    V_t(β) = Σ_{k≤t} γ^{t−k} (y(k) − φ(k)ᵀβ)² + γ^t (β − β0)ᵀ P0⁻¹ (β − β0),

because the information matrix R = P⁻¹ obeys R_t = γ R_{t−1} + φ_t φ_tᵀ (Sherman–Morrison
applied to the P update) and R_t β_t = γ R_{t−1} β_{t−1} + φ_t y(t). :func:`rls` computes
exactly this estimate, and its trajectory at up to ``snapshots`` instants, in
square-root-information form: the weighted rows [φ, y] are reduced block-wise by batched
Householder QR and the block factors are merged into the running factor. No
P matrix is ever formed, so the result keeps the accuracy of an orthogonal least-squares
solve (error ∝ cond(Φ)) where the covariance recursion loses it (error ∝ cond(Φ)²) —
which matters at the paper's 20 µs sampling, where the lagged regressors are nearly
collinear.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dgeqrf as _dgeqrf
from scipy.linalg.lapack import dtbtrs as _dtbtrs

__all__ = [
    "ArxModel",
    "RlsResult",
    "regressors",
    "rls",
    "predict_one_step",
    "simulate",
    "modal_frequencies",
    "expand_integrators",
    "difference",
]


# --------------------------------------------------------------------------- model


@dataclass(frozen=True)
class ArxModel:
    """A discrete ARX model A(q) y = B(q) u + e.

    Parameters
    ----------
    a : ndarray, shape (na,)
        a1..a_na of A(q) = 1 + a1 q⁻¹ + ... + a_na q⁻ⁿᵃ (eq. 5), dimensionless.
    b : ndarray, shape (nb,)
        b1..b_nb of B(q) = b1 q⁻ⁿᵏ + ... (eq. 6 with b0 = 0), units of y per unit of u.
    sample_time : float
        Ts, s.
    nk : int
        Input delay in samples: b[j] multiplies u(t − nk − j) (1 in the paper; 0 adds the direct term b0).
    integrators : int
        d: A(q) = (1 − q⁻¹)^d A'(q) is known to hold d poles at z = 1 (built in when estimated,
        docs/contract.md §4). ``a`` is the full A; :attr:`poles` reports the d integrators exactly.
    """

    a: np.ndarray
    b: np.ndarray
    sample_time: float
    nk: int = 1
    integrators: int = 0

    def __post_init__(self):
        object.__setattr__(self, "a", np.asarray(self.a, dtype=float).ravel())
        object.__setattr__(self, "b", np.asarray(self.b, dtype=float).ravel())

    @classmethod
    def from_theta(cls, theta: np.ndarray, na: int, nb: int, sample_time: float, nk: int = 1,
                   integrators: int = 0) -> "ArxModel":
        """Split β = [a1..a_na, b1..b_nb] (eq. 10) into a model; with ``integrators`` d, β holds A' and
        the model's A is (1 − q⁻¹)^d A' (:func:`expand_integrators`)."""
        theta = np.asarray(theta, dtype=float)
        return cls(expand_integrators(theta[:na], integrators), theta[na : na + nb], sample_time, nk, integrators)

    @property
    def na(self) -> int:
        return self.a.size

    @property
    def nb(self) -> int:
        return self.b.size

    @property
    def theta(self) -> np.ndarray:
        """β = [a1..a_na, b1..b_nb] (eq. 10)."""
        return np.concatenate([self.a, self.b])

    @property
    def num(self) -> np.ndarray:
        """Numerator of G(z⁻¹) = B/A in ascending powers of z⁻¹: [0]*nk + [b1..b_nb]."""
        return np.concatenate([np.zeros(self.nk), self.b])

    @property
    def den(self) -> np.ndarray:
        """Denominator in ascending powers of z⁻¹: [1, a1..a_na]."""
        return np.concatenate([[1.0], self.a])

    @property
    def a_prime(self) -> np.ndarray:
        """a'1..a'_{na−d} of A'(q) = A(q) / (1 − q⁻¹)^d (deflated by repeated cumulative sums)."""
        den = self.den
        for _ in range(self.integrators):
            den = np.cumsum(den)[:-1]
        return den[1:]

    @property
    def free_poles(self) -> np.ndarray:
        """Roots of A' (the poles the data placed), sorted by angle then magnitude."""
        if self.na - self.integrators == 0:
            return np.zeros(0, dtype=complex)
        p = np.roots(np.concatenate([[1.0], self.a_prime])).astype(complex)
        return p[np.lexsort((np.abs(p), np.abs(np.angle(p)), np.angle(p) < 0))]

    @property
    def poles(self) -> np.ndarray:
        """Roots of zⁿᵃ + a1 zⁿᵃ⁻¹ + ... + a_na, sorted by angle then magnitude (built-in integrators exactly 1)."""
        p = np.concatenate([np.ones(self.integrators, dtype=complex), self.free_poles])
        return p[np.lexsort((np.abs(p), np.abs(np.angle(p)), np.angle(p) < 0))]

    @property
    def max_pole_magnitude(self) -> float:
        p = self.poles
        return float(np.abs(p).max()) if p.size else 0.0

    @property
    def max_free_pole_magnitude(self) -> float:
        """Largest |z| of the poles other than the built-in integrators (0 when there are none)."""
        p = self.free_poles
        return float(np.abs(p).max()) if p.size else 0.0

    def scaled(self, u_scale: float, y_scale: float) -> "ArxModel":
        """The same model for physical signals when this one maps u/u_scale to y/y_scale.

        A(q) is unchanged; B(q) is multiplied by y_scale / u_scale.
        """
        return ArxModel(self.a, self.b * (y_scale / u_scale), self.sample_time, self.nk, self.integrators)

    def frequency_response(self, frequencies_hz: np.ndarray) -> np.ndarray:
        """G(e^{jωTs}) at ``frequencies_hz`` (Hz), complex, units of y per unit of u."""
        # B(z⁻¹)/A(z⁻¹) at z⁻¹ = e^{−jωTs} by Horner, as scipy.signal.freqz does for a frequency array
        # (numpy only: importing scipy.signal costs ~0.5 s per process)
        w = 2.0 * np.pi * np.asarray(frequencies_hz, float) * self.sample_time
        zm1 = np.exp(-1j * w)
        return np.polynomial.polynomial.polyval(zm1, self.num) / np.polynomial.polynomial.polyval(zm1, self.den)


def expand_integrators(a_prime: np.ndarray, integrators: int) -> np.ndarray:
    """a1..a_{na'+d} of A = (1 − q⁻¹)^d A' for A' = 1 + a'1 q⁻¹ + … (docs/contract.md §4)."""
    den = np.concatenate([[1.0], np.asarray(a_prime, dtype=float).ravel()])
    for _ in range(int(integrators)):
        den = np.convolve(den, [1.0, -1.0])
    return den[1:]


def difference(y: np.ndarray, integrators: int) -> np.ndarray:
    """Δ^d y = (1 − q⁻¹)^d y for t = d..N−1 (the first d samples have no complete past and are dropped)."""
    return np.diff(np.asarray(y, dtype=float), n=int(integrators))  # n = 0: y itself


def modal_frequencies(poles: np.ndarray, sample_time: float, imag_tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies and damping ratios of the oscillatory (complex) poles.

    Parameters
    ----------
    poles : ndarray of complex
        Discrete-time poles z.
    sample_time : float
        Ts, s.
    imag_tol : float
        A pole counts as complex when ``Im z > imag_tol · max(1, |z|)``; real poles
        (including negative real ones) carry no modal frequency.

    Returns
    -------
    frequencies_hz : ndarray
        f = |arg z| / (2π Ts) for each pole of positive imaginary part (one per conjugate
        pair), ascending, Hz (docs/contract.md §4).
    damping_ratios : ndarray
        ζ = −ln|z| / |ln z| of the same poles (the continuous pole s = ln(z)/Ts has
        ζ = −Re s / |s|), dimensionless.
    """
    z = np.asarray(poles, dtype=complex)
    z = z[z.imag > imag_tol * np.maximum(1.0, np.abs(z))]
    s = np.log(z)  # principal branch: arg in (-π, π]
    f = np.abs(s.imag) / (2 * np.pi * sample_time)
    zeta = -s.real / np.abs(s)
    order = np.argsort(f, kind="stable")
    return f[order], zeta[order]


# --------------------------------------------------------------------------- regression


def regressors(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int = 1) -> tuple[np.ndarray, np.ndarray, int]:
    """The ARX regression y(t) = φ(t)ᵀβ + e(t) for every t with a complete past (eqs. 8–9).

    Parameters
    ----------
    u, y : ndarray, shape (N,)
        Input and output samples.
    na, nb, nk : int
        Orders and input delay (nk ≥ 0; nk = 0 puts u(t) itself, the direct term b0, in the regressor).

    Returns
    -------
    phi : ndarray, shape (N − t0, na + nb)
        Row k is φ(t0 + k) = [−y(t−1) … −y(t−na), u(t−nk) … u(t−nk−nb+1)].
    target : ndarray, shape (N − t0,)
        y(t0 + k).
    t0 : int
        First sample with a complete regressor, max(na, nk + nb − 1).
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    n = y.size
    t0 = max(na, nk + nb - 1 if nb else 0)
    m = n - t0
    if m <= 0:
        raise ValueError(f"{n} samples are too few for na={na}, nb={nb}, nk={nk} (need more than {t0})")
    phi = np.empty((m, na + nb))
    for i in range(1, na + 1):
        phi[:, i - 1] = -y[t0 - i : n - i]
    for j in range(nb):
        lag = nk + j
        phi[:, na + j] = u[t0 - lag : n - lag]
    return phi, y[t0:].copy(), t0


# --------------------------------------------------------------------------- RLS


@dataclass(frozen=True)
class RlsResult:
    """Outcome of :func:`rls`.

    Attributes
    ----------
    theta : ndarray, shape (p,)
        β after the last row: the RLS estimate (eqs. 12–14).
    samples : ndarray of int, shape (k,)
        Number of rows processed at each snapshot (the last one is the number of rows).
    trajectory : ndarray, shape (k, p)
        β after ``samples[j]`` rows.
    theta_without_prior : ndarray, shape (p,)
        The minimiser of the same weighted cost without the P(0) term (for γ = 1: the
        batch least-squares solution, minimum-norm if Φ is rank deficient). Its distance
        to ``theta`` shows how much the prior, rather than the data, fixes β.
    condition_number : float
        2-norm condition number of the (weighted) regressor matrix Φ, from its triangular factor.
    start : int
        Rows solved in batch before the recursion (``exact``: the first snapshot with full rank;
        0 with a P(0) prior). Trajectory entries before it repeat the batch start.
    """

    theta: np.ndarray
    samples: np.ndarray
    trajectory: np.ndarray
    theta_without_prior: np.ndarray
    condition_number: float = float("nan")
    start: int = 0


def rls(
    phi: np.ndarray,
    target: np.ndarray,
    forgetting_factor: float = 1.0,
    initial_covariance: float | str = 1.0e6,
    theta0: np.ndarray | None = None,
    snapshots: int = 2000,
) -> RlsResult:
    """Recursive least squares with forgetting factor and P(0) = initial_covariance·I, or ``"exact"``.

    Computes exactly (up to rounding) what the recursion of eqs. 12–14 in its standard
    form K = Pφ/(γ + φᵀPφ), β ← β + K(y − φᵀβ), P ← (P − KφᵀP)/γ produces, without the
    sequential loop: β_t minimises Σ_{k≤t} γ^{t−k}(y_k − φ_kᵀβ)² + γ^t(β − β0)ᵀP0⁻¹(β − β0).

    Parameters
    ----------
    phi : ndarray, shape (M, p)
        Regressor rows φ(t)ᵀ in time order.
    target : ndarray, shape (M,)
        y(t) for each row.
    forgetting_factor : float
        γ in (0, 1]; the data memory is about 1/(1 − γ) rows (∞ for γ = 1).
    initial_covariance : float or "exact"
        P(0) = initial_covariance · I (> 0); a large value is a vague prior. The prior acts
        as a ridge penalty of weight γ^t / initial_covariance on β − β0. ``"exact"``: no prior;
        the recursion starts from the batch least-squares solution of its first rows (the first
        snapshot at which Φ has full rank, P(0) = (Φ₀ᵀΦ₀)⁻¹), so every later β_t is the
        (weighted) least-squares solution of all rows so far, and the last one that of all data.
    theta0 : ndarray, shape (p,), optional
        β(0), zero by default.
    snapshots : int
        Number of instants (equally spaced in rows, the last one at row M) at which the
        trajectory β_t is returned.

    Returns
    -------
    RlsResult

    Notes
    -----
    Square-root information form. With weights w_k = γ^{(t−k)/2}, β_t is the
    least-squares solution of the stacked rows [c I | c β0]·γ^{t/2} (c = P0^{-1/2}) and
    w_k [φ_kᵀ | y_k]. The rows are cut into ``snapshots`` blocks, each block is reduced to
    a (p+1)×(p+1) triangular factor by one batched Householder QR, and the running factor
    is updated once per block by the QR of [γ^{L/2}·running; block factor] (L = rows in
    the block). β at each snapshot follows by back substitution. Work: one QR of the data
    plus k small QRs.
    """
    phi = np.asarray(phi, dtype=float)
    target = np.asarray(target, dtype=float).ravel()
    m, p = phi.shape
    if target.size != m:
        raise ValueError(f"phi has {m} rows but target has {target.size} values")
    if not 0.0 < forgetting_factor <= 1.0:
        raise ValueError(f"forgetting factor must be in (0, 1], got {forgetting_factor}")
    exact = isinstance(initial_covariance, str)
    if exact and initial_covariance != "exact":
        raise ValueError(f"initial covariance must be > 0 or 'exact', got {initial_covariance!r}")
    if not exact and not initial_covariance > 0.0:
        raise ValueError(f"initial covariance must be > 0, got {initial_covariance}")
    theta0 = np.zeros(p) if theta0 is None else np.asarray(theta0, dtype=float).ravel()
    gamma = float(forgetting_factor)
    q = p + 1

    k = max(1, min(int(snapshots), m))
    length = -(-m // k)  # rows per block
    k = -(-m // length)
    ends = np.minimum(np.arange(1, k + 1) * length, m)  # rows processed after each block

    aug = np.zeros((k * length, q))
    aug[:m, :p] = phi
    aug[:m, p] = target
    if gamma < 1.0:
        rows = np.arange(k * length)
        block_end = np.repeat(ends, length)
        w = np.where(rows < m, gamma ** (0.5 * (block_end - 1 - rows)), 0.0)
        aug *= w[:, None]
    factors = np.linalg.qr(aug.reshape(k, length, q), mode="r")  # each block's own factor, (k, min(length, q), q)
    if length < q:  # padded with zero rows to (k, q, q)
        factors = np.concatenate([factors, np.zeros((k, q - length, q))], axis=1)

    # the data alone (no prior), weighted as at the last row: one QR of the block factors
    tail = gamma ** (0.5 * (m - ends)) if gamma < 1.0 else np.ones(k)
    r_data = np.linalg.qr((factors * tail[:, None, None]).reshape(-1, q), mode="r")
    theta_np = np.linalg.lstsq(r_data[:p, :p], r_data[:p, p], rcond=None)[0]

    # running factor: merge the prior with each block in turn (one small Householder QR
    # per block, LAPACK dgeqrf), the older factor decayed by γ^(rows of the block)/2
    cond = float(np.linalg.cond(r_data[:p, :p])) if p else 1.0
    running = np.zeros((q, q))
    if not exact:
        c = 1.0 / np.sqrt(initial_covariance)
        running[:p, :p] = c * np.eye(p)
        running[:p, p] = c * theta0
    decay = gamma ** (0.5 * np.diff(np.concatenate([[0], ends]))) if gamma < 1.0 else np.ones(k)
    out = np.empty((k, q, q))
    stack = np.empty((2 * q, q), order="F")
    upper = np.triu(np.ones((q, q), dtype=bool))
    for i in range(k):
        stack[:q] = running * decay[i] if gamma < 1.0 else running
        stack[q:] = factors[i]
        running = np.where(upper, _dgeqrf(stack)[0][:q], 0.0)
        out[i] = running

    r = out[:, :p, :p]
    z = out[:, :p, p:]
    start = 0
    if exact:
        # the recursion starts at the first snapshot whose rows determine β (full-rank factor)
        diag = np.abs(np.diagonal(r, axis1=1, axis2=2))
        full = diag.min(axis=1) > 1e-13 * np.maximum(diag.max(axis=1), np.finfo(float).tiny)
        if not full.any():
            trajectory = np.repeat(theta_np[None, :], k, axis=0)
            return RlsResult(theta=theta_np.copy(), samples=ends.astype(int), trajectory=trajectory,
                             theta_without_prior=theta_np, condition_number=float("inf"), start=int(m))
        j0 = int(np.argmax(full))
        trajectory = np.empty((k, p))
        trajectory[j0:] = np.linalg.solve(r[j0:], z[j0:])[..., 0]
        trajectory[:j0] = trajectory[j0]
        start = int(ends[j0])
    else:
        trajectory = np.linalg.solve(r, z)[..., 0]
    return RlsResult(theta=trajectory[-1].copy(), samples=ends.astype(int), trajectory=trajectory,
                     theta_without_prior=theta_np, condition_number=cond, start=start)


# --------------------------------------------------------------------------- prediction


def predict_one_step(model: ArxModel, u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """One-step-ahead prediction ŷ(t|t−1) = φ(t)ᵀβ (eq. 15) from measured u and y.

    Samples before the record are taken as zero, so ŷ(t) is exact for t ≥ max(na, nk+nb−1).

    Parameters
    ----------
    model : ArxModel
    u, y : ndarray, shape (N,)
        Measured input and output, in the model's units.

    Returns
    -------
    ndarray, shape (N,)
        ŷ(t) = (1 − A(q)) y(t) + B(q) u(t), computed as two FIR filters.
    """
    y = np.asarray(y, dtype=float)
    u = np.asarray(u, dtype=float)
    fy = np.concatenate([[0.0], -model.a])
    return _fir(fy, y) + _fir(model.num, u)


def _fir(b: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``Σ_j b_j x(t − j)`` for t = 0..N−1 with zeros before the record (a causal FIR filter)."""
    if b.size == 0:
        return np.zeros_like(x)
    return np.convolve(x, b)[: x.size]


def simulate(
    model: ArxModel,
    u: np.ndarray,
    u_past: np.ndarray | None = None,
    y_past: np.ndarray | None = None,
) -> np.ndarray:
    """Free-run (simulation) output y_s = B(q)/A(q) u, noise-free.

    Parameters
    ----------
    model : ArxModel
    u : ndarray, shape (N,)
        Input over the simulated span.
    u_past, y_past : ndarray, optional
        Measured input and output immediately before the span, oldest first (at least
        na and nk+nb−1 values are used; fewer are zero-padded on the left). The filter state
        is initialised from them (as scipy.signal.lfiltic would), so the simulation starts
        from the measured state; without them the system starts at rest.

    Returns
    -------
    ndarray, shape (N,)
        y_s(t), the recursion of scipy.signal.lfilter(num, den, u), equal up to rounding. An
        unstable model gives growing, possibly non-finite values (no exception).

    Notes
    -----
    The difference equation over the span is the banded unit lower-triangular Toeplitz system
    ``T_A y = B(q) u − (terms of A in the past outputs)``, solved by forward substitution
    (LAPACK ``dtbtrs``, O(N·na)) — the same recursion as ``scipy.signal.lfilter`` with the state
    of ``lfiltic``, with the products summed in another order.
    """
    u = np.asarray(u, dtype=float)
    y_past = np.zeros(0) if y_past is None else np.asarray(y_past, dtype=float)
    u_past = np.zeros(0) if u_past is None else np.asarray(u_past, dtype=float)
    num, den = model.num, model.den
    n, na, nb = u.size, den.size - 1, num.size - 1
    with np.errstate(all="ignore"):
        up = np.concatenate([np.zeros(max(0, nb - u_past.size)), u_past[max(0, u_past.size - nb):]])
        rhs = np.convolve(np.concatenate([up, u]), num)[nb : nb + n] if num.size else np.zeros(n)
        if na == 0 or n == 0:
            return rhs
        yp = np.concatenate([np.zeros(max(0, na - y_past.size)), y_past[max(0, y_past.size - na):]])
        if np.any(yp):
            m = min(na, n)  # rows t < na see past outputs: Σ_{i>t} a_i y(t − i)
            past = np.convolve(np.concatenate([yp, np.zeros(m)]), den)[na : na + m]
            rhs = rhs.copy()
            rhs[:m] -= past
        ab = np.empty((na + 1, n))
        ab[0] = 1.0
        ab[1:] = den[1:, None]
        y, info = _dtbtrs(ab, rhs[:, None], uplo="L", trans="N", diag="U")
    if info < 0:  # pragma: no cover - an argument error is a bug here
        raise RuntimeError(f"dtbtrs argument {-info} invalid")
    return y[:, 0]


#: poles reported as structural modes: lightly damped, and not the (split) rigid-body pair
MODE_DAMPING_MAX = 0.1
MODE_FREQUENCY_MIN = 0.5  # Hz


def lightly_damped_modes(freqs_hz, damping_ratios) -> list[float]:
    """The oscillatory poles that look like structural modes (ζ < 0.1, f > 0.5 Hz), ascending, Hz.

    The one definition of the model's "lightly damped modes": the identify table on the terminal,
    report.md, the README's results and ``flexid show`` all print this whole list, never a prefix
    of it. An ARX fit also returns heavily damped pairs that shape the noise or the zeros, and it
    splits the rigid body's double pole at z = 1 into a pair at a few mHz; model.json keeps them all.

    Parameters
    ----------
    freqs_hz : sequence of float
        Frequencies of the model's oscillatory poles, Hz (``modal_frequencies_hz`` of model.json).
    damping_ratios : sequence of float
        Their damping ratios, 1 (``damping_ratios`` of model.json), same order.

    Returns
    -------
    list of float
        The frequencies that pass the filter, in the order given (model.json lists them ascending).
    """
    return [float(f) for f, z in zip(freqs_hz, damping_ratios) if is_lightly_damped(f, z)]


def is_lightly_damped(frequency_hz: float, damping_ratio: float) -> bool:
    """Whether one oscillatory pole is a structural mode: ζ < :data:`MODE_DAMPING_MAX`, f > :data:`MODE_FREQUENCY_MIN`.

    The filter of :func:`lightly_damped_modes` and of the mode table of model.json, so both list
    the same modes. A pole without a frequency or damping (null in model.json) is not one.
    """
    return (frequency_hz is not None and damping_ratio is not None
            and damping_ratio < MODE_DAMPING_MAX and frequency_hz > MODE_FREQUENCY_MIN)
