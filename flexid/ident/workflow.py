"""The identification sweep of Sec. 2.2–2.3: prepare the data, fit ARX orders by RLS, validate.

Pure numerical core (no file I/O, no config objects): :func:`prepare` decimates,
normalises and splits the record (or takes a separate validation experiment),
:func:`fit_order` estimates one structure (order, delay nk, d built-in integrators) and
validates it, :func:`sweep` does every order and picks the best. The structures and the
validation kinds are described in docs/identification.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from flexid.errors import DataError
from flexid.ident import ROWS_PER_PARAMETER
from flexid.ident import validation as sysid
from flexid.ident.arx import (
    ArxModel,
    RlsResult,
    difference,
    is_lightly_damped,
    modal_frequencies,
    predict_one_step,
    regressors,
    rls,
    simulate,
)
from flexid.ident.uncertainty import parameter_covariance

#: criteria where the highest value wins (the others: lowest)
HIGHER_IS_BETTER = ("fit_percent",)

#: the words that mark an order's warning about its P(0) prior (:func:`sweep` makes them one line)
PRIOR_MARK = "the P(0) prior"
#: the words that mark an order's warning about a diverging free run (:func:`sweep` makes them one line)
DIVERGED_MARK = "the free-run simulation diverges"
#: the words that mark an order's warning about poles on or outside the unit circle (one line per sweep)
UNSTABLE_MARK = "on or outside the unit circle"
#: a P(0) prior that moves β by more than this (relative to batch least squares) is warned about
PRIOR_WARNING = 0.01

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
        Samples 0..n_estimation−1 estimate; with ``validation = "split"`` the rest validate.
    validation : str
        ``split`` (the rest of the record validates) or ``experiment`` (``u_validation``,
        ``y_validation``: a separate experiment from rest, normalised by the same scales).
    """

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    sample_time: float
    u_scale: float
    y_scale: float
    n_estimation: int
    decimate: int
    validation: str = "split"
    u_validation: np.ndarray | None = None
    y_validation: np.ndarray | None = None
    decimation_filter: str = "zero_phase"

    @property
    def n_validation(self) -> int:
        return int(self.validation_signals[1].size)

    @property
    def t_validation(self) -> np.ndarray:
        """Times of the validation samples, s (record time for split, experiment time from 0 otherwise)."""
        if self.validation == "experiment":
            return np.arange(self.y_validation.size) * self.sample_time
        return self.t[self.n_estimation :]

    @property
    def validation_signals(self) -> tuple[np.ndarray, np.ndarray]:
        """(u, y) of the validation samples, normalised."""
        if self.validation == "experiment":
            return self.u_validation, self.y_validation
        return self.u[self.n_estimation :], self.y[self.n_estimation :]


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
    validation: tuple[np.ndarray, np.ndarray] | None = None,
    decimation_filter: str = "zero_phase",
    n_parameters: int | None = None,
) -> Prepared:
    """Check, decimate (:func:`flexid.ident.validation.decimate`), normalise and split a record.

    Normalisation divides u and y by their largest absolute value over the record
    (no offset, so zero stays zero and the model stays linear, not affine), mapping both
    into [−1, 1] as in Sec. 2.3. The first ``floor(split·N)`` samples estimate; with
    ``validation = (u_v, y_v)`` (a separate experiment) the whole record estimates and the
    experiment, decimated by the same filter and divided by the same scales, validates.
    ``n_parameters`` (default 2·max_order) sizes the rows-per-parameter check.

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
    uv = yv = None
    if validation is not None:
        uv = np.asarray(validation[0], dtype=float).ravel()
        yv = np.asarray(validation[1], dtype=float).ravel()
        if uv.size != yv.size:
            raise DataError(f"validation experiment: {input_name} has {uv.size} samples but {output_name} has {yv.size}")
        for name, x in ((input_name, uv), (output_name, yv)):
            if not np.all(np.isfinite(x)):
                raise DataError(f"validation experiment: {name} has non-finite samples; identification needs finite data")
    if q > 1:
        u, y = sysid.decimate(u, q, decimation_filter), sysid.decimate(y, q, decimation_filter)
        if uv is not None:
            uv, yv = sysid.decimate(uv, q, decimation_filter), sysid.decimate(yv, q, decimation_filter)
    ts = sample_time * q
    n = y.size
    n_est = int(np.floor(split * n)) if uv is None else n
    p = 2 * int(max_order) if n_parameters is None else int(n_parameters)
    need = ROWS_PER_PARAMETER * p + max_order
    n_val = n - n_est if uv is None else uv.size
    if n_est < need or n_val < need:
        have = (f"{n} samples after decimate {q} give {n_est} for estimation and {n_val} for validation (split "
                f"{split:g}), but order {max_order} ({p} parameters) needs" if uv is None
                else f"{n} estimation and {n_val} validation samples after decimate {q}, but {p} parameters need")
        raise DataError(f"too few samples for order {max_order}: {have} at least {need} in each ({ROWS_PER_PARAMETER} "
                        f"per parameter); lower identify.orders or identify.decimate, or record (or simulate) longer")
    for name, x, part in ((input_name, u[:n_est], "estimation part"), (output_name, y, "record")):
        if np.ptp(x) == 0.0:
            raise DataError(f"{name} is constant ({x[0]:g}) over the {part}: there is nothing to identify")
    if normalize:
        u_scale = float(np.max(np.abs(u)))
        y_scale = float(np.max(np.abs(y)))
    else:
        u_scale = y_scale = 1.0
    t = np.arange(n) * ts
    if uv is not None:
        return Prepared(t, u / u_scale, y / y_scale, ts, u_scale, y_scale, n_est, q, "experiment",
                        uv / u_scale, yv / y_scale, decimation_filter)
    return Prepared(t, u / u_scale, y / y_scale, ts, u_scale, y_scale, n_est, q, decimation_filter=decimation_filter)


@dataclass
class OrderFit:
    """One ARX structure estimated on the estimation part and validated.

    All signals and metrics are in the model's (normalised) units unless said otherwise.
    ``order`` is the degree of A' and B; the model's A has degree order + integrators.
    """

    order: int
    model: ArxModel
    rls: RlsResult
    t0: int
    y_one_step: np.ndarray  # validation samples
    y_simulated: np.ndarray  # validation samples, free run (from the measured / estimated state, or from rest)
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
    residual_record: str  # the record the two correlation tests use: "validation" or "estimation"
    poles: np.ndarray
    modal_frequencies_hz: np.ndarray
    damping_ratios: np.ndarray
    stable: bool
    diverged: bool
    batch_ls_relative_difference: float
    condition_number: float
    initial_state: str
    warnings: list[str] = field(default_factory=list)
    #: σ̂²(ΦᵀΦ)⁻¹ of β = [a', b] on the estimation part, and σ̂² (flexid.ident.uncertainty; normalised units)
    parameter_covariance: np.ndarray | None = None
    noise_variance: float | None = None

    def criterion(self, name: str) -> float:
        return float(getattr(self, name))


def estimation_regression(data: Prepared, order: int, delay: int = 1, integrators: int = 0):
    """The regression of docs/contract.md §4 on the estimation part: Δ^d y(t) = φ(t)ᵀβ + e(t).

    φ(t) = [−w(t−1) … −w(t−order), u(t−nk) … u(t−nk−order+1)] with w = Δ^d y = (1 − q⁻¹)^d y,
    β = [a'1 … a'_order, b_0 … b_{order−1}] (b_j multiplies u(t − nk − j)).

    Returns
    -------
    phi, target : ndarray
    t0 : int
        Sample (of the record) of the first row.
    """
    n_est = data.n_estimation
    d = int(integrators)
    w = difference(data.y[:n_est], d)
    phi, target, t0 = regressors(data.u[d:n_est], w, order, order, delay)
    return phi, target, t0 + d


def fit_order(
    data: Prepared,
    order: int,
    *,
    delay: int = 1,
    integrators: int = 0,
    forgetting_factor: float = 1.0,
    initial_covariance: float | str = 1.0e6,
    initial_state: str = "measured",
    snapshots: int = 1000,
) -> OrderFit:
    """Estimate ARX with A = (1 − q⁻¹)^d A′, deg A′ = deg B = order, delay nk, by :func:`flexid.ident.arx.rls`.

    The paper's structure is ``delay = 1, integrators = 0``. Validation: :func:`validate`.
    AIC/FPE/MSE are also given on the estimation part (equation errors of the regression).
    """
    p = 2 * int(order)
    phi, target, t0 = estimation_regression(data, order, delay, integrators)
    est = rls(phi, target, forgetting_factor, initial_covariance, snapshots=snapshots)
    model = ArxModel.from_theta(est.theta, order, order, data.sample_time, delay, integrators)

    theta_ls = est.theta_without_prior
    denom = np.linalg.norm(theta_ls)
    ls_diff = float(np.linalg.norm(est.theta - theta_ls) / denom) if denom > 0 else 0.0
    resid_est = target - phi @ est.theta
    cov, sigma2 = parameter_covariance(phi, resid_est)
    out = validate(data, model, label=f"order {order}", initial_state=initial_state,
                   estimation_residuals=resid_est, estimation_input=data.u[t0 : data.n_estimation])
    if ls_diff > PRIOR_WARNING and initial_covariance != "exact":
        out["warnings"].append(_prior_warning(f"order {order}", initial_covariance, f"{100 * ls_diff:.3g}",
                                              f"= {est.condition_number:.3g}"))
    return OrderFit(
        order=int(order),
        model=model,
        rls=est,
        t0=t0,
        aic_estimation=sysid.aic(resid_est, p),
        fpe_estimation=sysid.fpe(resid_est, p),
        mse_one_step_estimation=sysid.loss(resid_est),
        batch_ls_relative_difference=ls_diff,
        condition_number=est.condition_number,
        parameter_covariance=cov,
        noise_variance=sigma2,
        **out,
    )


def free_response_basis(model: ArxModel, n: int) -> np.ndarray:
    """Columns h_i: the free run over n samples from y(−i) = 1 (i = 1..na), all else zero (model units)."""
    na = model.na
    basis = np.empty((n, na))
    zeros = np.zeros(n)
    for i in range(1, na + 1):
        past = np.zeros(na)
        past[na - i] = 1.0  # oldest first: y(−na) … y(−1)
        basis[:, i - 1] = simulate(model, zeros, None, past)
    return basis


def estimated_free_run(model: ArxModel, u: np.ndarray, y: np.ndarray, u_past: np.ndarray) -> np.ndarray:
    """Free run over the span of ``u`` from the initial state that best explains ``y`` (least squares).

    The past inputs are the measured ones (the torque is known exactly); the na past outputs
    y(−1) … y(−na) that set the state are chosen to minimise Σ (y − y_s)² over the span,
    MATLAB ``compare``'s default ``InitialCondition = 'e'``. The free run is linear in them:
    y_s = y_forced + H c with H from :func:`free_response_basis`.
    """
    with np.errstate(all="ignore"):
        forced = simulate(model, u, u_past, np.zeros(model.na))
        if model.na == 0 or not np.all(np.isfinite(forced)):
            return forced
        basis = free_response_basis(model, u.size)
        if not np.all(np.isfinite(basis)):
            return forced + np.nan
    c = np.linalg.lstsq(basis, y - forced, rcond=None)[0]
    return forced + basis @ c


def validate(data: Prepared, model: ArxModel, *, label: str = "model",
             initial_state: str = "measured", estimation_residuals: np.ndarray | None = None,
             estimation_input: np.ndarray | None = None) -> dict:
    """Validation quantities of ``model`` on the validation samples of ``data`` (OrderFit fields).

    ``split``: one-step prediction from the measured record (eq. 15); free run over the rest of
    the record from the ``measured`` samples just before it (0.1) or from the ``estimated`` state
    (:func:`estimated_free_run`). ``experiment``: one-step prediction and free run from rest on the
    validation experiment. Residual whiteness and residual–input cross-correlation use the
    validation residuals when the validation input varies, else the estimation residuals
    (``residual_record``). A model whose free run diverges (non-finite, or larger than
    DIVERGENCE_FACTOR × the largest measured |y|) gets ``mse_simulation = inf`` and
    ``fit_percent = -inf`` and a warning, never an exception; poles on or outside the unit
    circle other than the built-in integrators give ``stable = False`` and a warning.
    """
    p = 2 * model.nb if model.integrators else model.na + model.nb
    warnings: list[str] = []
    u_val, y_val = data.validation_signals
    if data.validation == "experiment":
        y1 = predict_one_step(model, u_val, y_val)
        ysim = simulate(model, u_val)
        state = "rest"
    else:
        n_est = data.n_estimation
        y1 = predict_one_step(model, data.u, data.y)[n_est:]
        hist = max(model.na, model.nb + model.nk - 1)
        u_past = data.u[max(0, n_est - hist) : n_est]
        if initial_state == "estimated":
            ysim = estimated_free_run(model, u_val, y_val, u_past)
        else:
            ysim = simulate(model, u_val, u_past, data.y[n_est - hist : n_est])
        state = initial_state
    resid = y_val - y1

    limit = DIVERGENCE_FACTOR * max(1.0, float(np.max(np.abs(data.y))))
    with np.errstate(invalid="ignore"):
        diverged = not bool(np.all(np.isfinite(ysim))) or float(np.max(np.abs(ysim))) > limit
    if diverged:
        mse_sim = float("inf")
        fit = float("-inf")
        warnings.append(_diverged_warning(label, [model]))
    else:
        mse_sim = sysid.mse(y_val, ysim)
        fit = sysid.fit_percent(y_val, ysim)
    poles = model.poles
    stable = bool(model.max_free_pole_magnitude < 1.0)
    if not stable and not diverged:
        warnings.append(_unstable_warning(label, [model]))
    freqs, zeta = modal_frequencies(poles, data.sample_time)
    record, r_resid, r_input = "validation", resid, u_val
    if np.ptp(u_val) == 0.0 and estimation_residuals is not None and np.ptp(estimation_input) > 0.0:
        record, r_resid, r_input = "estimation", estimation_residuals, estimation_input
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
        whiteness=sysid.whiteness(r_resid),
        cross_correlation=sysid.cross_correlation(r_resid, r_input),
        residual_record=record,
        poles=poles,
        modal_frequencies_hz=freqs,
        damping_ratios=zeta,
        stable=stable,
        diverged=diverged,
        initial_state=state,
        warnings=warnings,
    )


def _prior_warning(label: str, initial_covariance, moved: str, condition: str) -> str:
    """The warning of a P(0) prior that moves the estimate by ``moved`` %, ``condition`` its cond(Φ) (``= …``, ``up to …``)."""
    return (f"{label}: {PRIOR_MARK} (initial_covariance {initial_covariance:g}) moves the estimate by {moved} % "
            f"from least squares (cond(Φ) {condition}); identify.initial_covariance: exact removes it")


def _diverged_warning(label: str, models: list[ArxModel]) -> str:
    """The warning of free runs that diverge, with each model's largest pole magnitude."""
    largest = ", ".join(f"{m.max_pole_magnitude:.6g}" for m in models)
    return f"{label}: {DIVERGED_MARK} (largest pole magnitude {largest}); mse_simulation reported as inf"


def _unstable_warning(label: str, models: list[ArxModel]) -> str:
    """The warning of poles on or outside the unit circle, with each model's largest (its integrators left out)."""
    what = "poles other than the built-in integrators" if models[0].integrators else "poles"
    largest = ", ".join(f"{m.max_free_pole_magnitude:.9g}" for m in models)
    return (f"{label}: {what} {UNSTABLE_MARK} (largest magnitude {largest}); "
            "the free run stays bounded over the validation part")


def _orders(fits: list) -> str:
    return f"order{'s' * (len(fits) > 1)} {', '.join(str(f.order) for f in fits)}"


def _prior_line(fits: list, initial_covariance) -> str:
    moved = ", ".join(f"{100 * f.batch_ls_relative_difference:.3g}" for f in fits)
    return _prior_warning(_orders(fits), initial_covariance, moved, f"up to {max(f.condition_number for f in fits):.3g}")


#: the per-order warnings an order sweep prints as one line for all the orders that have them: mark -> line
SWEEP_SUMMARIES = ((PRIOR_MARK, _prior_line),
                   (DIVERGED_MARK, lambda fits, _: _diverged_warning(_orders(fits), [f.model for f in fits])),
                   (UNSTABLE_MARK, lambda fits, _: _unstable_warning(_orders(fits), [f.model for f in fits])))


def sweep_warnings(fits: list, initial_covariance) -> list[str]:
    """The warnings of an order sweep: one line per kind of :data:`SWEEP_SUMMARIES` naming every order
    that has it, then any other order's warnings as they are. Each order keeps its own in ``fit.warnings``."""
    lines = []
    for mark, line in SWEEP_SUMMARIES:
        having = [f for f in fits if any(mark in w for w in f.warnings)]
        if having:
            lines.append(line(having, initial_covariance))
    marks = [m for m, _ in SWEEP_SUMMARIES]
    return lines + [w for f in fits for w in f.warnings if not any(m in w for m in marks)]


def mode_table(freqs_hz, damping_ratios, beam_hz) -> list[dict]:
    """The identified lightly damped modes (ζ < MODE_DAMPING_MAX, f > MODE_FREQUENCY_MIN) against the beam's.

    Returns
    -------
    list of dict
        ``frequency_hz``, ``damping_ratio``, ``beam_frequency_hz`` (the nearest FD natural
        frequency, None without any), ``relative_error`` = (f − f_beam)/f_beam, and ``matched``:
        this is the identified mode nearest to that beam mode (False: an extra pole pair that
        shapes the fit, e.g. for the truncated modes or the noise), ascending in f.
    """
    beam = np.asarray(beam_hz, dtype=float)
    out = []
    for f, z in zip(freqs_hz, damping_ratios):
        if not is_lightly_damped(f, z):
            continue
        fb = float(beam[np.argmin(np.abs(beam - f))]) if beam.size else None
        out.append({"frequency_hz": float(f), "damping_ratio": float(z), "beam_frequency_hz": fb,
                    "relative_error": None if fb is None else float((f - fb) / fb)})
    for m in out:  # without beam modes (a recording) nothing is matched
        fb = m["beam_frequency_hz"]
        rivals = [abs(o["frequency_hz"] - fb) for o in out if fb is not None and o["beam_frequency_hz"] == fb]
        m["matched"] = fb is not None and abs(m["frequency_hz"] - fb) <= min(rivals)
    return out


def beam_mode_errors(modes: list[dict], beam_hz, nyquist_hz: float) -> list[dict]:
    """Per FD beam mode below Nyquist: the matched identified mode (:func:`mode_table`) and its relative error.

    ``frequency_hz`` and ``relative_error`` are None for a beam mode no identified mode matches.
    """
    out = []
    for fb in [float(f) for f in beam_hz if f < nyquist_hz]:
        hit = next((m for m in modes if m.get("matched") and m["beam_frequency_hz"] == fb), {})
        out.append({"beam_frequency_hz": fb,
                    **{k: hit.get(k) for k in ("frequency_hz", "damping_ratio", "relative_error")}})
    return out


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
    """Index of the best ``criterion`` (an :class:`OrderFit` metric: identify.select): lowest, or highest for
    fit_percent (ties and all-inf: the lowest order)."""
    values = np.array([f.criterion(criterion) for f in fits], dtype=float)
    if criterion in HIGHER_IS_BETTER:
        values = -values
    values = np.where(np.isnan(values), np.inf, values)
    return int(np.argmin(values))  # first minimum; fits are in ascending order


def sweep(
    data: Prepared,
    orders: Sequence[int],
    *,
    delay: int = 1,
    integrators: int = 0,
    forgetting_factor: float = 1.0,
    initial_covariance: float | str = 1.0e6,
    initial_state: str = "measured",
    select: str = "mse_one_step",
    snapshots: int = 1000,
    on_order: Callable[[OrderFit], None] | None = None,
) -> Sweep:
    """Fit every order (ascending) with the same structure and pick the best by ``select``."""
    fits = []
    for order in sorted(orders):
        fit = fit_order(data, order, delay=delay, integrators=integrators, forgetting_factor=forgetting_factor,
                        initial_covariance=initial_covariance, initial_state=initial_state, snapshots=snapshots)
        fits.append(fit)
        if on_order is not None:
            on_order(fit)
    best = select_best(fits, select)
    warnings = sweep_warnings(fits, initial_covariance)
    if not np.isfinite(fits[best].criterion(select)):
        warnings.append(f"every order has {select} = {fits[best].criterion(select):g}; order {fits[best].order} "
                        "(the lowest) is reported as best")
    return Sweep(data, fits, best, select, warnings)
