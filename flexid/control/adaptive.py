"""The self-tuning loop: the 2-DOF PID with its notch and reference shaper around the payload beam, with
online RLS in the loop, tracked modes, and controller updates with safeguards (docs/adaptive.md).

Pure numerical core: numpy (+ the flexid control/ident/plant cores), no file I/O, no config objects
other than plain parameter records.

One sample ``j`` of the loop (:func:`run_scenario`), all signals normalised as the model (``u`` in
units of ``u_scale`` N m, ``y`` of ``y_scale`` m)::

    y_j   = (tip_j + n_j) / y_scale                 measured tip displacement (sensor noise n_j, m)
    ρ_j   = Σ_i A_i r_{j−n_i}                       reference through the shaper (flexid.control.shaping on the
                                                    controller grid, impulses split between samples)
    u_j   = C x_c + D [ρ_j, y_j]                    the PID (flexid.control.pid, shift form, notch on y)
    x_c  ← A x_c + B [ρ_j, y_j]
    τ_j   = u_scale (u_j + d_j)                     hub torque, N m (d: the load at the plant input)
    x    ← A_d x + B_d τ_j                          the beam over one controller sample (flexid.plant.payload),
                                                    its payload changed at the scheduled sample first
    RLS  ← (φ_j, Δ^d y_j)                           flexid.ident.online, with u_j as the input it knows

Every ``mode_every`` samples the running model's modes are extracted with their frequency standard
deviation (from P); the first mode is *accepted* when ``std/f ≤ confidence``. An accepted first mode
more than ``shift_threshold`` away from the frequency the active controller was designed at proposes a
new controller: notch and shaper at the tracked frequency, gains from the offline gain schedule
interpolated in frequency (:class:`GainSchedule`). It is applied only if its loop on the *running
model* is stable with Ms ≤ ``ms_limit``; the switch is bumpless (:func:`bumpless_state`: the
controller state is chosen so that ``u_j`` is the old controller's). At every acceptance the active
controller is re-checked on the running model; if it fails (unstable or Ms above the limit) the loop
falls back to the last controller that passed. With ``proposal_samples`` (``adapt.update_at:
manoeuvre_start``) new designs are proposed only at the mode check at or just after a manoeuvre's start.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

from flexid.control.loops import close_loop
from flexid.control.pid import (
    ControllerMatrices,
    Notch,
    PIDStructure,
    controller_state_space,
)
from flexid.control.robust import LoopPlant, frequency_grid, model_plant
from flexid.control.shaping import GridShaper, design_shaper
from flexid.ident.arx import expand_integrators
from flexid.ident.online import (
    ArxRegressor,
    BlockRegressor,
    OnlineRls,
    modes_with_confidence,
)
from flexid.plant.payload import PayloadBeam, change_state

#: samples of reference history kept before t = 0 (the arm is at rest at zero tip displacement there, so the
#: reference is 0 and a longer shaper reads the first of them: exact for any length)
PAD = 1024


# --------------------------------------------------------------------------- one controller


@dataclass(frozen=True)
class ControllerDesign:
    """A complete controller: 2-DOF PID gains, the notch on the measurement and the reference shaper.

    Attributes
    ----------
    gains : tuple (kp, ki, kd, b)
        Normalised units (``tune.bounds``).
    notch_hz, shaper_hz : float or None
        Design frequencies, Hz (``None``: no notch / no shaper).
    shaper_kind : str
        The shaper, one of :data:`flexid.control.shaping.SHAPERS` (designed at ``shaper_hz``,
        ``shaper_zeta``; ``shaper_tolerance`` is EI's vibration limit V).
    """

    gains: tuple[float, float, float, float]
    N: float
    Ts: float
    notch_hz: float | None
    notch_zeta: tuple[float, float]
    shaper_hz: float | None
    shaper_zeta: float
    shaper_kind: str = "zvd"
    shaper_tolerance: float = 0.05

    @property
    def structure(self) -> PIDStructure:
        notch = None if self.notch_hz is None else Notch(float(self.notch_hz), *self.notch_zeta, self.Ts)
        return PIDStructure(self.N, self.Ts, True, notch)

    def matrices(self) -> ControllerMatrices:
        return controller_state_space(self.structure, [list(self.gains)])

    @property
    def switchable(self) -> bool:
        """Whether the loop can switch to this design bumplessly: its integrator absorbs the step in u
        (:func:`bumpless_state`), so it needs integral action (ki ≠ 0)."""
        return self.gains[1] != 0.0

    def shaper(self) -> GridShaper | None:
        """The reference shaper on the controller grid (docs/shaping.md): ``design_shaper(...).on_grid(Ts, "split")``."""
        if self.shaper_hz is None:
            return None
        return design_shaper([self.shaper_kind], [self.shaper_hz], [self.shaper_zeta],
                             self.shaper_tolerance).on_grid(self.Ts, "split")

    def retuned(self, frequency_hz: float, gains) -> "ControllerDesign":
        """The same design re-centred at ``frequency_hz`` (notch and shaper, where present) with ``gains``."""
        return replace(self, gains=tuple(float(g) for g in gains),
                       notch_hz=None if self.notch_hz is None else float(frequency_hz),
                       shaper_hz=None if self.shaper_hz is None else float(frequency_hz))

    def as_dict(self) -> dict:
        kp, ki, kd, b = self.gains
        return {"kp": kp, "ki": ki, "kd": kd, "b": b, "notch_hz": self.notch_hz, "shaper_hz": self.shaper_hz}


@dataclass(frozen=True)
class _Active:
    """A design with its matrices unpacked for the per-sample loop."""

    design: ControllerDesign
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    shaper_n: np.ndarray  # impulse samples
    shaper_a: np.ndarray  # and amplitudes (no shaper: one unit impulse at 0)

    @classmethod
    def of(cls, design: ControllerDesign) -> "_Active":
        M = design.matrices()
        sh = design.shaper()
        n, a = (np.zeros(1, dtype=np.int64), np.ones(1)) if sh is None else (sh.samples, sh.amplitudes)
        return cls(design, M.A[0], M.B[0], M.C[0], M.D[0], n, a)

    def shaped(self, r_pad: np.ndarray, j: int) -> float:
        """``ρ_j = Σ_i A_i r_{j−n_i}`` on the padded reference (module docstring)."""
        return float(self.shaper_a @ r_pad[np.maximum(PAD + j - self.shaper_n, 0)])


def bumpless_state(old: ControllerDesign, x_old: np.ndarray, new: ControllerDesign, r_old: float, r_new: float,
                   y: float) -> np.ndarray:
    """The state of ``new`` at a switch from ``old`` (state ``x_old``) at this sample.

    ``r_old``, ``r_new``: the reference through the old and the new shaper at this sample; ``y`` the
    measurement.

    The derivative filter's state is kept (it depends on N and the measurement only). A new notch starts
    from the steady state whose output equals the old filtered measurement ``y_f`` (so ``y_f`` is
    continuous); the integrator then absorbs the rest: ``ξ ← ξ + (u_old − u_new)``, so the new controller's
    output at this sample is the old one's (bumpless, exact up to rounding).
    """
    Mo, Mn = old.matrices(), new.matrices()
    u_old = float(Mo.C[0] @ x_old + Mo.D[0] @ np.array([r_old, y], dtype=float))
    x = np.zeros(Mn.A.shape[1])
    x[:2] = x_old[:2]
    if new.notch_hz is not None:
        if old.notch_hz is not None:
            _, _, Cn, Dn = Notch(old.notch_hz, *old.notch_zeta, old.Ts).matrices()
            yf_old = float(Cn @ x_old[2:4] + Dn * y)
        else:
            yf_old = float(y)
        g, _, _, d1, d2 = Notch(new.notch_hz, *new.notch_zeta, new.Ts).coefficients()
        level = (yf_old - g * y) / (1.0 - g)  # constant input whose steady state, with y now, gives yf_old
        x[2:4] = level / (1.0 + d1 + d2)
    c0 = float(Mn.C[0, 0])
    if c0 == 0.0:
        raise ValueError("a bumpless switch needs integral action in the new controller (ki > 0)")
    u_new = float(Mn.C[0] @ x + Mn.D[0] @ np.array([r_new, y], dtype=float))
    x[0] += (u_old - u_new) / c0
    return x


# --------------------------------------------------------------------------- checks and the schedule


def loop_metrics(plant_A, plant_B, plant_C, response, w, design: ControllerDesign) -> tuple[bool, float]:
    """Stability (closed-loop spectral radius < 1) and Ms = max|1/(1 + C_fb G)| on the grid ``w`` (rad/s).

    ``response`` is the plant's frequency response at ``exp(jwTs)``.
    """
    s = design.structure
    G = [list(design.gains)]
    Acl, _, _ = close_loop(plant_A, plant_B, plant_C, controller_state_space(s, G))
    rho = float(np.max(np.abs(np.linalg.eigvals(Acl[0]))))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        L = s.feedback_response(G, np.exp(1j * w * design.Ts))[0] * response
        ms = float(np.nanmax(1.0 / np.abs(1.0 + L)))
    return bool(rho < 1.0 and np.isfinite(ms)), ms


def running_model_response(theta: np.ndarray, structure: ArxRegressor, z: np.ndarray) -> np.ndarray:
    """``G(z) = z^−nk B(z⁻¹) / ((1 − z⁻¹)^d A'(z⁻¹))`` of the running ARX model ``theta`` at the points ``z``.

    Evaluated in factored form (A' and the d integrators apart): near z = 1 the expanded ``A`` loses every
    digit to cancellation, the factors do not; and it is two polynomial evaluations per point, not a solve.
    """
    zi = 1.0 / np.asarray(z, dtype=complex)
    poly = np.polynomial.polynomial.polyval
    num = zi**structure.nk * poly(zi, theta[structure.na:])
    den = (1.0 - zi) ** structure.integrators * poly(zi, np.concatenate([[1.0], theta[: structure.na]]))
    with np.errstate(divide="ignore", invalid="ignore"):  # the integrators' pole at z = 1 may sit on a grid's end
        return num / den


@dataclass(frozen=True)
class RunningModelPlant(LoopPlant):
    """The running ARX model as a tuning plant (:func:`flexid.control.robust.model_plant`), its frequency
    response from :func:`running_model_response` (the re-tuning's Ms on a few thousand points per call)."""

    theta: np.ndarray | None = None
    structure: ArxRegressor | None = None

    @classmethod
    def of(cls, theta: np.ndarray, structure: ArxRegressor, Ts: float, u_scale: float) -> "RunningModelPlant":
        theta = np.array(theta, dtype=float)
        base = model_plant(expand_integrators(theta[: structure.na], structure.integrators), theta[structure.na:],
                           structure.nk, Ts, u_scale)
        return cls(**{f.name: getattr(base, f.name) for f in fields(LoopPlant)}, theta=theta, structure=structure)

    def frequency_response(self, z: np.ndarray) -> np.ndarray:
        return running_model_response(self.theta, self.structure, z)


def model_check(theta: np.ndarray, structure: ArxRegressor, design: ControllerDesign) -> tuple[bool, float]:
    """:func:`loop_metrics` of ``design`` on the running ARX model ``theta`` (normalised units)."""
    plant = RunningModelPlant.of(theta, structure, design.Ts, 1.0)
    w = frequency_grid([plant], design.Ts, points=1500)
    resp = plant.frequency_response(np.exp(1j * w * design.Ts))
    return loop_metrics(plant.A, plant.B, plant.C, resp, w, design)


@dataclass(frozen=True)
class GainSchedule:
    """Gains tuned offline at a grid of first-mode frequencies, interpolated linearly in frequency.

    Attributes
    ----------
    frequencies_hz : ndarray (m,)
        The FD first mode of each grid payload, ascending.
    gains : ndarray (m, 4)
        ``[kp, ki, kd, b]`` tuned there.
    """

    frequencies_hz: np.ndarray
    gains: np.ndarray

    def at(self, frequency_hz: float) -> np.ndarray:
        """Gains at ``frequency_hz`` (clamped to the grid's ends)."""
        return np.array([np.interp(frequency_hz, self.frequencies_hz, g) for g in self.gains.T])


# --------------------------------------------------------------------------- the scenario


@dataclass(frozen=True)
class Scenario:
    """What the loop runs through: reference, load, sensor noise and the beam, at the controller rate.

    Attributes
    ----------
    reference : ndarray (K,)
        Raw (unshaped) reference, normalised output units.
    load : ndarray (K,)
        Load at the plant input, normalised control units.
    noise : ndarray (K,)
        Sensor noise on the tip displacement, m.
    beam : PayloadBeam
    u_scale, y_scale : float
        N m and m per normalised unit.
    dither : ndarray (K,), optional
        Known excitation added to the controller output (normalised control units); the online
        identification sees ``u + dither`` as the input.
    """

    reference: np.ndarray
    load: np.ndarray
    noise: np.ndarray
    beam: PayloadBeam
    u_scale: float
    y_scale: float
    dither: np.ndarray | None = None

    @property
    def samples(self) -> int:
        return int(self.reference.size)


@dataclass(frozen=True)
class Adaptation:
    """Parameters of the self-tuning loop (``adapt.*``; docs/adaptive.md)."""

    structure: ArxRegressor
    theta0: np.ndarray
    P0: np.ndarray
    forgetting_factor: float
    max_covariance: float
    mode_every: int
    confidence: float
    shift_threshold: float
    ms_limit: float
    schedule: GainSchedule | None
    min_interval: int = 0
    search_band: float = 0.3
    max_damping: float = 0.1
    prefilter: np.ndarray | None = None  # second-order sections applied to w and u alike (docs/adaptive.md)
    recheck_every: int = 25  # accepted mode checks between re-checks of the active controller on the running model (5 s at 0.2 s)
    #: "schedule" (gains from :attr:`schedule`), "retune" (``retune(theta, frequency_hz, design) → gains or
    #: None``, on the running model), "both" (the schedule's, and the retuned gains if those fail the check)
    update: str = "schedule"
    retune: object = None
    #: samples at which a new controller may be proposed (the mode checks at or just after each manoeuvre's
    #: start, so that a move runs with one controller from its first sample); None: at every accepted check
    proposal_samples: frozenset | None = None


@dataclass
class LoopRecord:
    """Per-sample signals (sample j at t = j Ts) and the adaptation's events."""

    t: np.ndarray
    reference: np.ndarray
    shaped_reference: np.ndarray
    u: np.ndarray
    torque: np.ndarray
    y: np.ndarray
    tip_displacement: np.ndarray
    tip_deflection: np.ndarray
    payload_mass: np.ndarray
    tracked: list = field(default_factory=list)       # {t, frequency_hz, std_hz, accepted}
    updates: list = field(default_factory=list)       # {t, sample, design, ms_model, kind}
    rejected: list = field(default_factory=list)      # {t, frequency_hz, reason, ms_model}
    theta: np.ndarray | None = None                   # running parameters at the mode checks (n_checks, p)
    trace_P: np.ndarray | None = None                 # tr P at the mode checks
    final_design: ControllerDesign | None = None
    #: time (s) of the mode check at which the RLS's information matrix could no longer be inverted in double
    #: precision (plain forgetting without excitation: P grows as λ^−t); None if it never was
    estimator_lost_at: float | None = None


class _Tracker:
    """The online identification and the decision logic of one run (state of the adaptation)."""

    def __init__(self, ad: Adaptation, design: ControllerDesign, Ts: float):
        self.ad = ad
        self.Ts = Ts
        self.rls = OnlineRls(ad.theta0, ad.P0, ad.forgetting_factor, max_covariance=ad.max_covariance)
        self.rows = BlockRegressor(ad.structure, ad.mode_every, ad.prefilter)
        self.buf_y: list[float] = []
        self.buf_u: list[float] = []
        self.f_track = design.notch_hz or design.shaper_hz
        self.good: list[ControllerDesign] = [design]
        self.last_update = -10**9
        self.checks = 0
        self.thetas, self.traces = [], []
        self.lost_at: float | None = None  # the estimator wound up past double precision (:meth:`identify`)

    def _passing_ms(self, design: ControllerDesign) -> float | None:
        """Ms of ``design`` on the running model when its loop there is stable with Ms ≤ ``ms_limit``, else None."""
        ok, ms = model_check(self.rls.theta, self.ad.structure, design)
        return ms if ok and ms <= self.ad.ms_limit else None

    def observe(self, y: float, u: float) -> None:
        """Keep the sample; the RLS takes the block at the next mode check (:meth:`identify`)."""
        self.buf_y.append(y)
        self.buf_u.append(u)

    def identify(self, t: float) -> None:
        """The RLS update with the samples since the last check (one block: the same estimate as sample by sample).

        If the block leaves the information matrix singular or not finite (plain forgetting, ``max_covariance``
        null, without excitation: P grows as λ^−t), the estimator is lost at ``t`` (s): the last finite
        estimate is kept and no further block is taken.

        ``A'(q) L w = B(q) L u`` holds for any filter L applied to both: same parameters, the fit weighted
        towards L's pass band (where the modes are, away from Δ²'s noise gain at Nyquist).
        """
        if self.buf_y and self.lost_at is None:
            phi, w = self.rows.rows(np.array(self.buf_y), np.array(self.buf_u))
            theta, P = self.rls.theta, self.rls.P
            try:
                with np.errstate(all="ignore"):  # a wound-up block's overflow is detected here, not warned about
                    self.rls.update_block(phi, w)
                lost = not (np.isfinite(self.rls.theta).all() and np.isfinite(self.rls.P).all())
            except np.linalg.LinAlgError:  # R singular or not finite: P has wound up past double precision
                lost = True
            if lost:  # the last finite estimate is kept; no mode is tracked from here on
                self.rls.theta, self.rls.P = theta, P
                self.lost_at = t
        self.buf_y, self.buf_u = [], []

    def first_mode(self, P: np.ndarray):
        """The tracked first mode: the lightly damped mode nearest the last accepted one, within the search band."""
        na = self.ad.structure.na
        modes = modes_with_confidence(self.rls.theta[:na], P[:na, :na], self.rls.noise_variance, self.Ts,
                                      self.ad.max_damping, near=self.f_track, band=self.ad.search_band)
        return modes[0] if modes else None

    def _candidate(self, f: float, active: ControllerDesign):
        """The first proposal (schedule, then retune, as ``update`` says) that passes on the running model."""
        tried, ms, why = [], None, "no proposal"
        if self.ad.update in ("schedule", "both"):
            tried.append(lambda: active.gains if self.ad.schedule is None else self.ad.schedule.at(f))
        if self.ad.update in ("retune", "both") and self.ad.retune is not None:
            tried.append(lambda: self.ad.retune(self.rls.theta, f, active))
        for make in tried:
            gains = make()
            if gains is None:
                why = "re-tuning found no feasible gains"
                continue
            cand = active.retuned(f, gains)
            if not cand.switchable:
                why, ms = "no integral action (ki = 0): no bumpless switch to it", None
                continue
            ok, ms = model_check(self.rls.theta, self.ad.structure, cand)
            if ok and ms <= self.ad.ms_limit:
                return cand, ms, None
            why = "unstable on the running model" if not ok else f"Ms {ms:.3g} > {self.ad.ms_limit:g} on the running model"
            ms = ms if ok else None
        return None, ms, why

    def decide(self, j: int, active: ControllerDesign, rec: LoopRecord) -> ControllerDesign | None:
        """At a mode check: the design to switch to, or None."""
        t = j * self.Ts
        self.identify(t)
        self.thetas.append(self.rls.theta.copy())
        P = self.rls.P
        self.traces.append(float(np.trace(P)) if self.lost_at is None else float("inf"))
        m = self.first_mode(P) if self.lost_at is None else None
        if m is None:
            rec.tracked.append({"t": t, "frequency_hz": None, "std_hz": None, "accepted": False})
            return None
        accepted = bool(m.std_hz <= self.ad.confidence * m.frequency_hz)
        rec.tracked.append({"t": t, "frequency_hz": m.frequency_hz, "std_hz": m.std_hz, "accepted": accepted})
        if not accepted:
            return None
        self.f_track = m.frequency_hz
        self.checks += 1
        if self.checks % self.ad.recheck_every == 0 and self._passing_ms(active) is None:
            # fallback: the newest earlier design that passes on the running model
            for old in reversed(self.good[:-1]):
                if old.switchable and (ms_o := self._passing_ms(old)) is not None:
                    return self._switch(rec, j, old, ms_o, "fallback")
        f0 = active.notch_hz or active.shaper_hz
        if abs(m.frequency_hz - f0) <= self.ad.shift_threshold * f0 or j - self.last_update < self.ad.min_interval:
            return None
        if self.ad.proposal_samples is not None and j not in self.ad.proposal_samples:
            return None  # tracking (and the fallback above) go on; a new design waits for the next move's start
        cand, ms, why = self._candidate(m.frequency_hz, active)
        if cand is None:
            rec.rejected.append({"t": t, "frequency_hz": m.frequency_hz, "ms_model": ms, "reason": why})
            self.last_update = j  # the next attempt waits min_interval as after an update
            return None
        return self._switch(rec, j, cand, ms, "update")

    def _switch(self, rec: LoopRecord, j: int, design: ControllerDesign, ms: float, kind: str) -> ControllerDesign:
        """``design``, recorded as the switch (``kind``: update or fallback) at sample ``j``, Ms ``ms`` on the running model."""
        rec.updates.append({"t": j * self.Ts, "sample": j, "design": design, "ms_model": ms, "kind": kind})
        self.good.append(design)
        self.last_update = j
        return design


def run_scenario(sc: Scenario, design: ControllerDesign, adaptation: Adaptation | None = None,
                 forced: dict[int, ControllerDesign] | None = None) -> LoopRecord:
    """Run the loop through the scenario (module docstring); ``adaptation=None`` keeps ``design`` fixed.

    ``forced`` (sample → design) switches the controller at those samples regardless (bumpless), for tests.
    """
    beam = sc.beam
    K = sc.samples
    changes = {}
    for s, seg in zip(beam.change_samples(), range(1, len(beam.changes) + 1)):
        changes.setdefault(s, []).append(seg)
    lb = beam.beams[0]
    x = np.zeros(lb.Ad.shape[0])
    act = _Active.of(design)
    xc = np.zeros(act.A.shape[0])
    tracker = None if adaptation is None else _Tracker(adaptation, design, beam.sample_time)
    every = 0 if adaptation is None else int(adaptation.mode_every)
    forced = forced or {}
    r_raw = np.asarray(sc.reference, dtype=float)
    r_pad = np.concatenate([np.zeros(PAD), r_raw])  # the arm at rest at 0 before t = 0: the first move is shaped too
    out = {k: np.empty(K) for k in ("rs", "u", "tau", "y", "tip", "defl")}
    us, ys = float(sc.u_scale), float(sc.y_scale)
    dither = np.zeros(K) if sc.dither is None else np.asarray(sc.dither, dtype=float)
    rec = LoopRecord(t=np.arange(K) * beam.sample_time, reference=r_raw, shaped_reference=out["rs"], u=out["u"],
                     torque=out["tau"], y=out["y"], tip_displacement=out["tip"], tip_deflection=out["defl"],
                     payload_mass=beam.payload_at(K))
    for j in range(K):
        for nxt in changes.get(j, ()):
            x = change_state(lb, beam.beams[nxt], x)
            lb = beam.beams[nxt]
        outs = lb.C @ x
        y = (outs[1] + sc.noise[j]) / ys
        rs = act.shaped(r_pad, j)
        new = forced.get(j)
        if tracker is not None and every and j and j % every == 0:
            new = tracker.decide(j, act.design, rec) or new
        if new is not None and new is not act.design:
            nxt_act = _Active.of(new)
            rs_new = nxt_act.shaped(r_pad, j)
            xc = bumpless_state(act.design, xc, new, rs, rs_new, y)
            act, rs = nxt_act, rs_new
        u = float(act.C @ xc + act.D[0] * rs + act.D[1] * y)
        xc = act.A @ xc + act.B[:, 0] * rs + act.B[:, 1] * y
        v = u + dither[j]
        tau = us * (v + sc.load[j])
        out["rs"][j], out["u"][j], out["tau"][j], out["y"][j] = rs, u, tau, y
        out["tip"][j], out["defl"][j] = outs[1], outs[2]
        if tracker is not None:
            tracker.observe(y, v)
        x = lb.Ad @ x + lb.Bd * tau
    if tracker is not None:
        rec.theta = np.array(tracker.thetas) if tracker.thetas else np.zeros((0, adaptation.theta0.size))
        rec.trace_P = np.array(tracker.traces)
        rec.estimator_lost_at = tracker.lost_at
    rec.final_design = act.design
    return rec


# --------------------------------------------------------------------------- the manoeuvres and their metrics


def manoeuvre_reference(targets, duration: float, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Reference steps to each target in turn, ``duration`` s apart; returns ``(r, start samples)``."""
    per = int(round(duration / Ts))
    if per < 2:
        raise ValueError(f"manoeuvre duration {duration!r} s is shorter than two samples of {Ts!r} s")
    targets = np.asarray(targets, dtype=float)
    return np.repeat(targets, per), np.arange(targets.size) * per


def residual_start(residual_after: float, Ts: float) -> int:
    """The first sample of a move's residual window: the first k with k·Ts ≥ ``residual_after`` (s), to a
    billionth of a sample (k·Ts and t[a + k] − t[a] round either side of a window set at a sample)."""
    return max(0, int(np.ceil(residual_after / Ts - 1e-9)))


def manoeuvre_metrics(rec: LoopRecord, starts: np.ndarray, targets, y_scale: float, residual_after: float,
                      band: float = 0.02) -> list[dict]:
    """Per move: residual tip deflection (RMS from ``residual_after`` s after its start, m), overshoot (%),
    2 % settling time (s, after the start; ``inf`` if never inside the band to the end), peak torque (N m).

    Overshoot and settling are those of the noise-free tip displacement (normalised) relative to the step
    from the previous target (0 before the first), as MATLAB's stepinfo on that window; a move of zero
    height has ``nan`` for both.
    """
    t = rec.t
    K = t.size
    ends = np.append(starts[1:], K)
    prev = np.concatenate([[0.0], np.asarray(targets, dtype=float)[:-1]])
    out = []
    for a, b, target, before in zip(starts, ends, targets, prev):
        tt = t[a:b] - t[a]
        y = rec.tip_displacement[a:b] / y_scale
        step = float(target) - float(before)
        defl = rec.tip_deflection[a:b]
        late = defl[residual_start(residual_after, t[1] - t[0]):] if K > 1 else defl[tt >= residual_after]
        res = float(np.sqrt(np.mean(late * late))) if late.size else float("nan")
        if step != 0.0:
            os = max(0.0, float(np.max((y - target) * np.sign(step)))) / abs(step) * 100.0
            outside = np.flatnonzero(np.abs(y - target) > band * abs(step))
            if outside.size == 0:
                settle = 0.0
            elif outside[-1] + 1 < tt.size:
                settle = float(tt[outside[-1] + 1])
            else:
                settle = float("inf")
        else:
            os = settle = float("nan")
        out.append({"start": float(t[a]), "end": float(t[b - 1] + (t[1] - t[0] if K > 1 else 0.0)),
                    "target": float(target), "residual_tip_deflection": res, "overshoot_percent": os,
                    "settling_time": settle, "peak_torque": float(np.max(np.abs(rec.torque[a:b])))})
    return out


def active_design_at(rec: LoopRecord, initial: ControllerDesign, sample: int) -> ControllerDesign:
    """The controller active at ``sample`` (the last update at or before it)."""
    return next((u["design"] for u in reversed(rec.updates) if u["sample"] <= sample), initial)


def time_to_adapt(residuals: list[float], first_after: int, before_level: float, factor: float = 1.2) -> int | None:
    """1-based count of the first move after the change (index ``first_after`` on) whose residual is
    within ``factor`` × ``before_level``; None if none is."""
    return next((k for k, r in enumerate(residuals[first_after:], start=1)
                 if np.isfinite(r) and r <= factor * before_level), None)
