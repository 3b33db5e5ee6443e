"""The identification sweep of Sec. 2.2–2.3: prepare the data, fit ARX orders by RLS, validate.

Pure numerical core (no file I/O, no config objects): :func:`prepare` decimates,
normalises and splits the record, :func:`fit_order` estimates and validates one order,
:func:`sweep` does every order and picks the best.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from flexid.errors import DataError
from flexid.ident import validation as sysid
from flexid.ident.arx import (
    ArxModel,
    RlsResult,
    modal_frequencies,
    predict_one_step,
    regressors,
    rls,
    simulate,
)

CRITERIA = ("mse_one_step", "mse_simulation", "aic", "fpe")

#: the estimation part must hold at least this many regressor rows per parameter
ROWS_PER_PARAMETER = 10

#: a free run whose |y| exceeds this multiple of max |y measured| has diverged
DIVERGENCE_FACTOR = 1e6


@dataclass(frozen=True)
class Prepared:
    """The record as the identification sees it.

    Attributes
    ----------
    t : ndarray
        Sample times after decimation, s.
    u, y : ndarray
        Input and output after decimation, divided by ``u_scale`` and ``y_scale``.
    sample_time : float
        Ts after decimation, s.
    u_scale, y_scale : float
        Physical = normalised × scale (1.0 when not normalising), units of u and y.
    n_estimation : int
        Samples 0..n_estimation−1 estimate, the rest validate.
    """

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    sample_time: float
    u_scale: float
    y_scale: float
    n_estimation: int
    decimate: int

    @property
    def n_validation(self) -> int:
        return self.y.size - self.n_estimation


def prepare(
    u: np.ndarray,
    y: np.ndarray,
    sample_time: float,
    *,
    decimate: int = 1,
    normalize: bool = True,
    split: float = 0.5,
    max_order: int = 2,
    input_name: str = "input",
    output_name: str = "output",
) -> Prepared:
    """Check, decimate (:func:`flexid.sysid.decimate`), normalise and split a record.

    Normalisation divides u and y by their largest absolute value over the record
    (no offset, so zero stays zero and the model stays linear, not affine), mapping both
    into [−1, 1] as in Sec. 2.3. The first ``floor(split·N)`` samples estimate.

    Raises
    ------
    DataError
        Non-finite samples, a constant input or output, or too few samples for
        ``max_order`` (fewer than ROWS_PER_PARAMETER regressor rows per parameter in the
        estimation part or in the validation part).
    """
    u = np.asarray(u, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if u.size != y.size:
        raise DataError(f"{input_name} has {u.size} samples but {output_name} has {y.size}")
    for name, x in ((input_name, u), (output_name, y)):
        bad = ~np.isfinite(x)
        if bad.any():
            first = int(np.argmax(bad))
            raise DataError(
                f"{name} has {int(bad.sum())} non-finite samples (NaN or inf), the first at sample {first} "
                f"(t = {first * sample_time:g} s); identification needs finite data"
            )
    q = int(decimate)
    if q > 1:
        u, y = sysid.decimate(u, q), sysid.decimate(y, q)
    ts = sample_time * q
    n = y.size
    n_est = int(np.floor(split * n))
    p = 2 * int(max_order)
    need = ROWS_PER_PARAMETER * p + max_order
    if n_est < need or n - n_est < need:
        raise DataError(
            f"too few samples for order {max_order}: {n} samples after decimate {q} give {n_est} for estimation "
            f"and {n - n_est} for validation (split {split:g}), but order {max_order} ({p} parameters) needs at least "
            f"{need} in each ({ROWS_PER_PARAMETER} per parameter); lower identify.orders or identify.decimate, "
            f"or simulate longer"
        )
    for name, x, part in ((input_name, u[:n_est], "estimation part"), (output_name, y, "record")):
        if np.ptp(x) == 0.0:
            raise DataError(f"{name} is constant ({x[0]:g}) over the {part}: there is nothing to identify")
    if normalize:
        u_scale = float(np.max(np.abs(u)))
        y_scale = float(np.max(np.abs(y)))
    else:
        u_scale = y_scale = 1.0
    t = np.arange(n) * ts
    return Prepared(t, u / u_scale, y / y_scale, ts, u_scale, y_scale, n_est, q)


@dataclass
class OrderFit:
    """One ARX order estimated on the estimation part and validated on the rest.

    All signals and metrics are in the model's (normalised) units unless said otherwise.
    """

    order: int
    model: ArxModel
    rls: RlsResult
    t0: int
    y_one_step: np.ndarray  # validation part
    y_simulated: np.ndarray  # validation part, free run from the measured state
    residuals: np.ndarray  # validation one-step errors
    mse_one_step: float
    mse_simulation: float
    fit_percent: float  # of the free run (MATLAB compare's default)
    fit_percent_one_step: float
    aic: float
    fpe: float
    aic_estimation: float
    fpe_estimation: float
    mse_one_step_estimation: float
    whiteness: sysid.CorrelationTest
    cross_correlation: sysid.CorrelationTest
    poles: np.ndarray
    modal_frequencies_hz: np.ndarray
    damping_ratios: np.ndarray
    stable: bool
    diverged: bool
    batch_ls_relative_difference: float
    warnings: list[str] = field(default_factory=list)

    def criterion(self, name: str) -> float:
        return float(getattr(self, name))


def fit_order(
    data: Prepared,
    order: int,
    *,
    forgetting_factor: float = 1.0,
    initial_covariance: float = 1.0e6,
    snapshots: int = 1000,
    max_lag: int = 25,
) -> OrderFit:
    """Estimate ARX(order, order, nk=1) by :func:`flexid.arx.rls` and validate it.

    Validation (samples n_estimation..N−1): one-step prediction from measured data
    (eq. 15); free-run simulation initialised from the measured samples just before the
    validation part; fit %, normalised AIC and FPE of the one-step residuals (MATLAB
    definitions, :mod:`flexid.sysid`); residual whiteness and residual–input
    cross-correlation. AIC/FPE/MSE are also given on the estimation part.
    """
    na = nb = int(order)
    p = na + nb
    n_est = data.n_estimation
    phi, target, t0 = regressors(data.u[:n_est], data.y[:n_est], na, nb, 1)
    est = rls(phi, target, forgetting_factor, initial_covariance, snapshots=snapshots)
    model = ArxModel.from_theta(est.theta, na, nb, data.sample_time, 1)

    theta_ls = est.theta_without_prior
    denom = np.linalg.norm(theta_ls)
    ls_diff = float(np.linalg.norm(est.theta - theta_ls) / denom) if denom > 0 else 0.0
    resid_est = target - phi @ est.theta
    return OrderFit(
        order=int(order),
        model=model,
        rls=est,
        t0=t0,
        aic_estimation=sysid.aic(resid_est, p),
        fpe_estimation=sysid.fpe(resid_est, p),
        mse_one_step_estimation=sysid.loss(resid_est),
        batch_ls_relative_difference=ls_diff,
        **validate(data, model, max_lag=max_lag, label=f"order {order}"),
    )


def validate(data: Prepared, model: ArxModel, *, max_lag: int = 25, label: str = "model") -> dict:
    """Validation quantities of ``model`` on the validation part of ``data`` (OrderFit fields).

    A model whose free run diverges (non-finite, or larger than DIVERGENCE_FACTOR × the
    largest measured |y|) gets ``mse_simulation = inf`` and ``fit_percent = -inf`` and a
    warning, never an exception; poles on or outside the unit circle give ``stable =
    False`` and a warning.
    """
    n_est = data.n_estimation
    p = model.na + model.nb
    warnings: list[str] = []
    pred = predict_one_step(model, data.u, data.y)
    y_val = data.y[n_est:]
    y1 = pred[n_est:]
    resid = y_val - y1

    hist = max(model.na, model.nb + model.nk - 1)
    ysim = simulate(model, data.u[n_est:], data.u[n_est - hist : n_est], data.y[n_est - hist : n_est])
    limit = DIVERGENCE_FACTOR * max(1.0, float(np.max(np.abs(data.y))))
    with np.errstate(invalid="ignore"):
        diverged = not bool(np.all(np.isfinite(ysim))) or float(np.max(np.abs(ysim))) > limit
    if diverged:
        mse_sim = float("inf")
        fit = float("-inf")
        warnings.append(
            f"{label}: the free-run simulation diverges (largest pole magnitude "
            f"{model.max_pole_magnitude:.6g}); mse_simulation reported as inf"
        )
    else:
        mse_sim = sysid.mse(y_val, ysim)
        fit = sysid.fit_percent(y_val, ysim)
    poles = model.poles
    stable = bool(model.max_pole_magnitude < 1.0)
    if not stable and not diverged:
        warnings.append(
            f"{label}: poles on or outside the unit circle (largest magnitude {model.max_pole_magnitude:.9g}); "
            "the free run stays bounded over the validation part"
        )
    freqs, zeta = modal_frequencies(poles, data.sample_time)
    return dict(
        y_one_step=y1,
        y_simulated=ysim,
        residuals=resid,
        mse_one_step=sysid.mse(y_val, y1),
        mse_simulation=mse_sim,
        fit_percent=fit,
        fit_percent_one_step=sysid.fit_percent(y_val, y1),
        aic=sysid.aic(resid, p),
        fpe=sysid.fpe(resid, p),
        whiteness=sysid.whiteness(resid, max_lag),
        cross_correlation=sysid.cross_correlation(resid, data.u[n_est:], max_lag),
        poles=poles,
        modal_frequencies_hz=freqs,
        damping_ratios=zeta,
        stable=stable,
        diverged=diverged,
        warnings=warnings,
    )


@dataclass
class Sweep:
    data: Prepared
    fits: list[OrderFit]
    best: int  # index into fits
    select: str
    warnings: list[str]

    @property
    def best_fit(self) -> OrderFit:
        return self.fits[self.best]


def select_best(fits: Sequence[OrderFit], criterion: str) -> int:
    """Index of the lowest ``criterion`` (ties and all-inf: the lowest order)."""
    if criterion not in CRITERIA:
        raise ValueError(f"unknown criterion {criterion!r}; allowed: {', '.join(CRITERIA)}")
    values = np.array([f.criterion(criterion) for f in fits], dtype=float)
    values = np.where(np.isnan(values), np.inf, values)
    return int(np.argmin(values))  # first minimum; fits are in ascending order


def sweep(
    data: Prepared,
    orders: Sequence[int],
    *,
    forgetting_factor: float = 1.0,
    initial_covariance: float = 1.0e6,
    select: str = "mse_one_step",
    snapshots: int = 1000,
    on_order: Callable[[OrderFit], None] | None = None,
) -> Sweep:
    """Fit every order (ascending) and pick the best by ``select`` (lowest wins)."""
    fits = []
    for order in sorted(orders):
        fit = fit_order(data, order, forgetting_factor=forgetting_factor, initial_covariance=initial_covariance, snapshots=snapshots)
        fits.append(fit)
        if on_order is not None:
            on_order(fit)
    best = select_best(fits, select)
    warnings = [w for f in fits for w in f.warnings]
    if not np.isfinite(fits[best].criterion(select)):
        warnings.append(f"every order has {select} = inf; order {fits[best].order} (the lowest) is reported as best")
    return Sweep(data, fits, best, select, warnings)
