"""Constrained, robust tuning: the PID (either structure of :mod:`flexid.control.pid`) on several
plants at once — the ARX model and FD beams at the controller rate — with a load-disturbance
term, constraints and the feasibility ranking. ``docs/tuning.md`` states the rules.

Every plant is a strictly proper discrete system ``x⁺ = A x + B v``, ``y = C x`` in normalised
units (``v`` the plant input = PID output + load, ``y`` the measured output), built by
:func:`model_plant` (the ARX model in regressor coordinates) or :func:`fd_plant` (the FD beam,
the zero-order hold of :func:`flexid.control.lti.zoh_discretise`, the discretisation the evaluate
stage uses). :class:`RobustCost` simulates a population on all plants in one batched per-sample
recursion (the plants padded to one state size), for a unit-height step of the reference and, when
``load_amplitude`` is set, a step load at the plant input with ``r = 0``.

Ranking (Deb's feasibility rule, as one scalar the optimisers minimise)::

    feasible  (every constraint holds on every plant)    → J / (1 + J)          in [0, 1)
    infeasible                                           → 1 + V / (1 + V)      in [1, 2)
    unstable on any plant, or a non-finite response      → 2 + S / (1 + S)      in [2, 3]

with ``J`` the worst plant's cost, ``V`` the total relative violation (sum over plants and
constraints of ``max(0, value/limit − 1)`` for upper limits, ``max(0, 1 − value/limit)`` for lower
ones) and ``S`` the total instability ``Σ_plants max(0, ρ − 1)`` (ρ the closed loop's spectral
radius; ``3`` when it is not finite). So a feasible candidate always beats an infeasible one, a
stable one always beats an unstable one, and each class ranks by cost, violation or instability:
a search whose first population holds no stable candidate still moves towards stability.
"""

from __future__ import annotations

import dataclasses
import functools
import operator
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from flexid.control.constraints import CONSTRAINTS
from flexid.control.cost import COSTS, ErrorSums
from flexid.control.loops import arx_regressor_plant, close_loop
from flexid.control.lti import state_space_frequency_response, zoh_discretise
from flexid.control.pid import ControllerMatrices, PIDStructure, controller_state_space
from flexid.threads import TaskThreads, plant_threads

__all__ = ["CONSTRAINTS", "LoopPlant", "RobustCost", "Evaluation", "model_plant", "fd_plant", "rank_value",
           "INFEASIBLE_RANK", "UNSTABLE_RANK", "NONFINITE_RANK",
           "frequency_grid", "batch_margins"]

#: ranked values from here on are infeasible (stable) candidates, see :func:`rank_value`
INFEASIBLE_RANK = 1.0
#: ranked values from here on are unstable candidates (on at least one plant)
UNSTABLE_RANK = 2.0
#: the rank of a candidate whose instability could not be measured (a non-finite spectral radius)
NONFINITE_RANK = 3.0


@dataclass(frozen=True)
class LoopPlant:
    """One tuning plant in normalised units.

    Attributes
    ----------
    name : str
        ``model``, ``fd:damping_ratio=…,payload_mass=…`` (:func:`fd_plant`), ``model_sample:…`` or ``model_modes:…``.
    A, B, C : ndarray
        ``x⁺ = A x + B v``, ``y = C x`` at the controller sample time.
    u_scale : float
        N m per normalised control unit (physical torque = ``u_scale · u``).
    damping_ratio, payload_mass : float or None
        The FD variant (``None`` for the model).
    resonances : ndarray
        Angular frequencies (rad/s) and damping of the plant's lightly damped poles, shape (m, 2),
        where the frequency grid is refined.
    """

    name: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    u_scale: float
    damping_ratio: float | None = None
    payload_mass: float | None = None
    resonances: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    arx: tuple | None = None

    def kernel_plant(self):
        """The plant as :mod:`flexid.control.kernel` steps it: the ARX difference equation when
        ``arx = (a, b')`` is set (``b'`` with the delay's leading zeros), else the modal form."""
        from flexid.control.kernel import KernelPlant
        from flexid.control.modal import modal_plant

        if self.arx is not None:
            a, bb = self.arx
            return KernelPlant("arx", a=np.ascontiguousarray(a, dtype=float), b=np.ascontiguousarray(bb, dtype=float))
        return KernelPlant("block", modal=modal_plant(self.A, self.B, self.C))

    def frequency_response(self, z: np.ndarray) -> np.ndarray:
        """``G(z) = C (zI − A)⁻¹ B`` at the points ``z``."""
        return state_space_frequency_response(self.A, self.B, self.C, z)


def _resonances(A: np.ndarray, Ts: float, zeta_max: float = 0.2) -> np.ndarray:
    lam = np.linalg.eigvals(A)
    lam = lam[(lam.imag > 0) & (np.abs(lam) > 0)]
    w = np.angle(lam) / Ts
    sigma = -np.log(np.abs(lam)) / Ts
    zeta = sigma / np.hypot(w, sigma)
    keep = np.abs(zeta) < zeta_max
    return np.column_stack([w[keep], np.abs(zeta[keep])])


def model_plant(a, b, nk: int, Ts: float, u_scale: float) -> LoopPlant:
    """The identified ARX model (normalised units) in regressor coordinates."""
    A, B, C = arx_regressor_plant(a, b, nk)  # C = [−a, b′]: b′ is b behind the delay's nk − 1 leading zeros
    na = np.size(a)
    return LoopPlant("model", A, B, C, float(u_scale), resonances=_resonances(A, Ts), arx=(-C[:na], C[na:]))


def fd_plant(fd_state_space, hold: int, u_scale: float, y_scale: float, *, damping_ratio: float,
             payload_mass: float) -> LoopPlant:
    """The FD beam seen by the controller: ZOH over ``hold`` FD steps (:func:`zoh_discretise`), normalised.

    Parameters
    ----------
    fd_state_space : DiscreteStateSpace
        :meth:`flexid.plant.beam.FDModel.state_space` at Δt (torque in N m, outputs in rad/m; the tip
        displacement, row 1 of its C, is measured).
    hold : int
        FD steps per controller sample.
    u_scale, y_scale : float
        Normalisation: ``τ = u_scale v``, ``y = tip / y_scale``.
    damping_ratio, payload_mass : float
        The variant, for the plant's name and the tables.
    """
    Ad, Bd, _, _ = zoh_discretise(fd_state_space.A, fd_state_space.B, hold)
    Ts = hold * fd_state_space.dt
    name = f"fd:damping_ratio={damping_ratio:g},payload_mass={payload_mass:g}"
    return LoopPlant(name, Ad, Bd * float(u_scale), fd_state_space.C[1] / float(y_scale), float(u_scale),
                     float(damping_ratio), float(payload_mass), resonances=_resonances(Ad, Ts))


def frequency_grid(plants, Ts: float, points: int = 3000, decades: float = 5.0, local: int = 81) -> np.ndarray:
    """Angular frequencies (rad/s) for Ms and the margins: a log grid below Nyquist plus ``local``
    points within ±20 half-power bandwidths of every lightly damped plant pole."""
    wn = np.pi / Ts
    w = [np.geomspace(wn * 10.0**-decades, wn, points)]
    for p in plants:
        for wr, z in p.resonances:
            half = max(z, 1e-4) * wr
            w.append(wr + half * np.linspace(-20.0, 20.0, local))
    w = np.concatenate(w)
    return np.unique(w[(w > 0) & (w <= wn)])


def rank_value(cost: np.ndarray, violation: np.ndarray, stable: np.ndarray,
               instability: np.ndarray | None = None) -> np.ndarray:
    """The scalar of the feasibility rule (module docstring).

    ``J/(1+J)`` if feasible, ``1 + V/(1+V)`` if stable but infeasible, ``2 + S/(1+S)`` if unstable
    (or with a non-finite cost), ``S = instability ≥ 0`` the total excess of the spectral radius
    over 1 (:data:`NONFINITE_RANK` = 3 where ``S`` is not finite or not given).

    All three maps are increasing and their ranges are ordered, so the order is that of the rule;
    bounding the infeasible values below 2 keeps the GA's roulette (eq. 17, weights
    ``c_max − c_i``) selective among feasible candidates when a population also holds badly
    infeasible ones (the GA leaves values ≥ :data:`UNSTABLE_RANK` out of the roulette while any
    population member is below it). Every value is finite.
    """
    cost, violation = np.asarray(cost, dtype=float), np.asarray(violation, dtype=float)
    feasible = violation <= 0
    with np.errstate(invalid="ignore", over="ignore"):
        val = np.where(feasible, cost / (1.0 + cost), 1.0 + violation / (1.0 + violation))
        if instability is None:
            bad = np.full(np.shape(val), NONFINITE_RANK)
        else:
            s = np.maximum(0.0, np.asarray(instability, dtype=float))
            bad = np.where(np.isfinite(s), UNSTABLE_RANK + s / (1.0 + s), NONFINITE_RANK)
    ok = np.asarray(stable, bool) & np.isfinite(val) & np.isfinite(cost)
    return np.where(ok, val, bad)


def batch_margins(L: np.ndarray) -> dict:
    """Ms, gain margin (dB) and phase margin (deg) of loops ``L`` (P, W), sampled on an ascending frequency grid.

    Ms = max |1/(1 + L)| over the grid. Crossovers are located between grid points by linear
    interpolation (of ``Im L`` for the phase crossover, of ``log|L|`` for the gain crossover),
    with python-control's choices: the phase crossover whose margin is nearest 1 in the log
    sense, the gain crossover with the smallest |phase margin|; ``inf`` where there is none.
    """
    L = np.atleast_2d(L)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ms = np.max(1.0 / np.abs(1.0 + L), axis=1)
        lm = np.log(np.abs(L))
    P = L.shape[0]
    gm_db = np.full(P, np.inf)
    pm = np.full(P, np.inf)
    im = L.imag
    for i in range(P):
        # phase crossovers
        s = np.sign(im[i])
        idx = np.nonzero(s[:-1] * s[1:] < 0)[0]
        margins = []
        for j in idx:
            f = im[i, j] / (im[i, j] - im[i, j + 1])
            Lc = L[i, j] + f * (L[i, j + 1] - L[i, j])
            if Lc.real < 0 and abs(L[i, j + 1] - L[i, j]) < 0.5 * abs(Lc) + 1e-300:
                margins.append(-20.0 * np.log10(abs(Lc.real)))
        gm_db[i] = min(margins, key=abs, default=np.inf)  # the first of the smallest |margin|
        # gain crossovers
        s = np.sign(lm[i])
        idx = np.nonzero((s[:-1] * s[1:] < 0) & np.isfinite(lm[i, :-1]) & np.isfinite(lm[i, 1:]))[0]
        margins = []
        for j in idx:
            f = lm[i, j] / (lm[i, j] - lm[i, j + 1])
            ph0, ph1 = np.angle(L[i, j]), np.angle(L[i, j + 1])
            dph = np.remainder(ph1 - ph0 + np.pi, 2 * np.pi) - np.pi
            margins.append(np.remainder(np.degrees(ph0 + f * dph), 360.0) - 180.0)
        pm[i] = min(margins, key=abs, default=np.inf)
    return {"sensitivity_peak": ms, "gain_margin_db": gm_db, "phase_margin_deg": pm}


@dataclass
class Evaluation:
    """Everything :class:`RobustCost` computes for a population (arrays over candidates, per plant)."""

    value: np.ndarray  # (P,) the ranked scalar
    cost: np.ndarray  # (P,) worst plant's cost
    plant_cost: np.ndarray  # (nplants, P)
    violation: np.ndarray  # (P,)
    stable: np.ndarray  # (nplants, P)
    spectral_radius: np.ndarray  # (nplants, P)
    constraints: dict  # name -> (nplants, P) values
    metrics: dict  # overshoot_percent, settling_time, peak_torque, sensitivity_peak, ... (nplants, P)

    @property
    def feasible(self) -> np.ndarray:
        return np.isfinite(self.value) & (self.value < INFEASIBLE_RANK)

    @property
    def instability(self) -> np.ndarray:
        """``S = Σ_plants max(0, ρ − 1)`` per candidate (nan if a spectral radius is not finite; a
        loop certified stable without its radius, ``nan`` there, counts 0)."""
        rho = np.where(self.stable & np.isnan(self.spectral_radius), 0.0, self.spectral_radius)
        return np.sum(np.maximum(0.0, rho - 1.0), axis=0)


class RobustCost:
    """The constrained worst-plant cost of a population of gain vectors.

    Parameters
    ----------
    plants : sequence of LoopPlant
        The tuning plants (the cost is the worst plant's).
    structure : PIDStructure
        Controller structure, filter coefficient N and sample time Ts.
    samples : int
        Horizon K of the simulated responses.
    reference : float
        Step height R (normalised output units).
    cost : str
        A name in :data:`flexid.control.cost.COSTS` (of the step error ``r − y``).
    load_amplitude, load_weight : float
        Step load at the plant input (normalised control units) and the weight of its output's IAE,
        ``Ts Σ |y|``, added to each plant's cost.
    constraints : mapping
        ``name → limit`` (:data:`CONSTRAINTS`); each must hold on every plant.
    settling_band : float
        Settling band (fraction of the final value).

    Notes
    -----
    Calling the object with gains (P, 3 or 4) returns the ranked values; :meth:`evaluate` returns
    the :class:`Evaluation`. Stability is decided by the eigenvalues of each closed loop
    (:func:`flexid.control.loops.close_loop`), computed for every candidate (a non-finite response
    is unstable whatever they say; their spectral radius grades the instability). ``evaluations``
    counts candidates; ``unstable_from`` (= :data:`UNSTABLE_RANK`) tells the optimisers' records
    and the GA's roulette which values are unstable.
    """

    unstable_from = UNSTABLE_RANK

    def __init__(self, plants, structure: PIDStructure, samples: int, reference: float = 1.0, cost: str = "mse",
                 load_amplitude: float = 0.0, load_weight: float = 0.0, constraints: Mapping[str, float] | None = None,
                 settling_band: float = 0.02, reference_sequence=None):
        if cost not in COSTS:
            raise ValueError(f"unknown cost {cost!r}; allowed: {', '.join(COSTS)}")
        self.plants = list(plants)
        self.structure = structure
        self.K, self.R, self.cost = int(samples), float(reference), cost
        self.load_amplitude, self.load_weight = float(load_amplitude), float(load_weight)
        self.constraints = dict(constraints or {})
        for k in self.constraints:
            if k not in CONSTRAINTS:
                raise ValueError(f"unknown constraint {k!r}; allowed: {', '.join(CONSTRAINTS)}")
        self.band = float(settling_band)
        self.Ts = structure.Ts
        if reference_sequence is None:
            self._r_seq = np.full(self.K, self.R)
        else:
            self._r_seq = np.asarray(reference_sequence, dtype=float).ravel()
            if self._r_seq.size != self.K or not np.isfinite(self._r_seq).all():
                raise ValueError(f"reference_sequence must hold {self.K} finite samples, got {self._r_seq.size}")
        # the plants side by side (flexid.threads: the CPUs this process may use, FLEXID_PLANT_THREADS)
        self._tasks = TaskThreads(plant_threads(len(self.plants)))
        self._us = np.array([p.u_scale for p in self.plants])
        self._margins = any(k in self.constraints for k in ("gain_margin_db", "phase_margin_deg"))
        self._need_freq = self._margins or "sensitivity_peak" in self.constraints
        self._w = frequency_grid(self.plants, self.Ts)
        self._zw = np.exp(1j * self._w * self.Ts)
        self.evaluations = 0
        self._ranked: dict[bytes, float] = {}  # gain vector (its bytes) -> ranked value, see __call__

    # -- simulation -------------------------------------------------------------------------
    def _rows(self, G, final: np.ndarray):
        """The scenario rows of a population (:class:`flexid.control.kernel.LoopRows`): step rows
        (``r`` = the reference sequence, ``d = 0``) then, with a load, load rows (``r = 0``, ``d`` = amplitude)."""
        from flexid.control.kernel import LoopRows

        s = self.structure
        P = G.shape[0]
        M = dataclasses.replace(s, notch=None).matrices(s.z_parameters(G), delta=False)  # the PID part; the notch apart
        S = 2 if self.load_amplitude != 0.0 else 1
        K = self.K
        r = np.zeros((S, K))
        d = np.zeros((S, K))
        r[0] = self._r_seq
        if S == 2:
            d[1] = self.load_amplitude
        tile = lambda v: np.ascontiguousarray(np.tile(v, S))  # noqa: E731
        # the notch's [a11, a12, c1, c2, dn] (zeros without one)
        An, _, Cn, dn = s.notch.matrices() if s.notch is not None else (np.zeros((2, 2)), None, np.zeros(2), 0.0)
        notch = np.array([An[0, 0], An[0, 1], Cn[0], Cn[1], dn], dtype=float)
        fin = np.ones(S * P)
        fin[:P] = final
        return LoopRows(dr=tile(M.D[:, 0]), dy=tile(-M.D[:, 1]), kiT=tile(M.B[:, 0, 0]), k2=tile(-M.C[:, 1]),
                        cr=float(M.B[0, 1, 0]), pole=s.pole, notch=notch, has_notch=s.notch is not None,
                        r=r, d=d, target=np.array([self.R, 0.0])[:S], final=fin, band=self.band)

    @functools.cached_property
    def _kernel_plants(self) -> list:  # the plants as the kernel steps them, built on first use
        return [p.kernel_plant() for p in self.plants]

    def _run_jobs(self, G, record: bool) -> list:
        """One job per plant (a callable without arguments): :func:`flexid.control.kernel.run` of
        ``G``'s rows on it (the step rows' final value from :meth:`dc_gain`)."""
        from flexid.control import kernel

        final = self.dc_gain(G) * self.R
        rows = self._rows(G, final[0])  # built once; only the step rows' final value differs by plant
        load = rows.final[G.shape[0]:]
        return [functools.partial(kernel.run, kp, dataclasses.replace(rows, final=np.concatenate([final[i], load])),
                                  self.K, record=record)
                for i, kp in enumerate(self._kernel_plants)]

    def simulate(self, G) -> dict:
        """Per-sample responses of every candidate on every plant: ``y_step``, ``u_step``, ``y_load`` (nplants, P, K)."""
        G = self.structure.gains(G)
        P = G.shape[0]
        runs = self._tasks.map(operator.call, self._run_jobs(G, record=True))  # the plants side by side
        Y = np.array([r["y"] for r in runs])
        U = np.array([r["u"] for r in runs])
        out = {"y_step": Y[:, :P], "u_step": U[:, :P]}
        if self.load_amplitude != 0.0:
            out["y_load"] = Y[:, P:]
        return out

    def _responses(self, G, runs: list, sel: np.ndarray | None = None) -> dict:
        """Per plant and candidate (nplants, P): ``cost``, ``finite`` and the step metrics, from the kernel's sums.

        ``cost`` is the registered cost's ``from_sums`` of the error sums (``R = 1``: the sums are
        those of ``e = R − y`` itself) plus the load term ``w Ts Σ|y_load|``; a cost without a
        ``from_sums`` form is taken from the recorded error with its ``of_error``. A response that is
        not finite has every metric (and its cost) ``inf``. ``sel``: only those candidates are
        simulated (the others' values are ``inf``); ``runs``: their kernel results, already computed
        (:meth:`_run_jobs` of ``G[sel]`` with ``record=`` :meth:`_records`).
        """
        if sel is not None and sel.size < G.shape[0]:
            full = {k: np.full((len(self.plants), G.shape[0]), np.inf) for k in
                    ("cost", "overshoot_percent", "settling_time", "end_error", "peak_torque")}
            full["finite"] = np.zeros((len(self.plants), G.shape[0]), dtype=bool)
            if sel.size:
                for k, v in self._responses(G[sel], runs).items():
                    full[k][:, sel] = v
            return full
        P, K, Ts = G.shape[0], self.K, self.Ts
        cost = COSTS[self.cost]
        pick = lambda key, sl: np.array([r[key][sl] for r in runs])  # noqa: E731
        st, ld = slice(0, P), slice(P, 2 * P)
        finite = pick("finite", st)
        with np.errstate(over="ignore", invalid="ignore"):
            if self._records():
                pc = np.asarray(cost.of_error(self.R - pick("y", st), Ts), dtype=float)
            else:
                pc = np.asarray(cost.from_sums(ErrorSums(pick("sq", st), pick("ab", st), pick("kab", st)), K, Ts, 1.0),
                                dtype=float)
            if self.load_amplitude != 0.0:
                pc = pc + self.load_weight * Ts * pick("ab", ld)
                finite &= pick("finite", ld)
        finite &= np.isfinite(pc)
        last, e0, e1 = pick("last", st), pick("e0", st), pick("e1", st)
        any_out = last >= 0
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.where(e0 != e1, (e0 - self.band) / (e0 - e1), 1.0)
        settling = np.where(any_out, (last + frac) * Ts, 0.0)
        settling = np.where(any_out & (last == K - 1), np.inf, settling)
        return {
            "cost": np.where(finite, pc, np.inf),
            "finite": finite,
            "overshoot_percent": np.where(finite, np.maximum(0.0, pick("max_s", st) - 1.0) * 100.0, np.inf),
            "settling_time": np.where(finite, settling, np.inf),
            "end_error": np.where(finite, pick("end_err", st), np.inf),
            "peak_torque": np.where(finite, pick("max_u", st) * self._us[:, None], np.inf),
        }

    def _records(self) -> bool:
        """Whether the kernel must record the responses (a cost without a ``from_sums`` form)."""
        return COSTS[self.cost].from_sums is None

    # -- stability --------------------------------------------------------------------------
    def _radius_jobs(self, G, which: np.ndarray, rho: np.ndarray) -> list:
        """One job per plant with loops to decide: the closed loops' eigenvalues of the candidates
        ``which[i]`` (``which`` of bool, nplants × P), their largest modulus written into ``rho[i]``."""
        ctrl = controller_state_space(self.structure, G)  # the idle integrators parked at z = 0

        def one(i, sel):
            p = self.plants[i]
            sub = ControllerMatrices(ctrl.A[sel], ctrl.B[sel], ctrl.C[sel], ctrl.D[sel])
            Acl, _, _ = close_loop(p.A, p.B, p.C, sub)
            rho[i, sel] = np.max(np.abs(np.linalg.eigvals(Acl)), axis=1)

        sels = [np.flatnonzero(w) for w in which]
        return [functools.partial(one, i, sel) for i, sel in enumerate(sels) if sel.size]

    # -- the cost ---------------------------------------------------------------------------
    def dc_gain(self, G) -> np.ndarray:
        """Steady-state ``y/r`` of each loop (1 with integral action), shape (nplants, P)."""
        s = self.structure
        G = s.gains(G)
        out = np.ones((len(self.plants), G.shape[0]))
        noint = G[:, 1] == 0.0
        if noint.any():
            one = np.array([1.0 + 0j])
            cfb = s.feedback_response(G[noint], one)[:, 0].real
            cff = s.reference_response(G[noint], one)[:, 0].real
            for i, p in enumerate(self.plants):
                try:
                    g1 = float(p.C @ np.linalg.solve(np.eye(p.A.shape[0]) - p.A, p.B))
                except np.linalg.LinAlgError:
                    g1 = np.inf
                if not np.isfinite(g1) or abs(g1) > 1e12:
                    out[i, noint] = cff / cfb
                else:
                    out[i, noint] = cff * g1 / (1.0 + cfb * g1)
        return out

    @functools.cached_property
    def _frequency(self):  # Ms and the Nyquist count, built on first use
        from flexid.control.frequency import LoopFrequency

        return LoopFrequency(self.plants, self._kernel_plants, self.structure, self._w)

    @functools.cached_property
    def _plants_on_grid(self) -> np.ndarray:  # G of every plant on the grid (nplants, W), for the margins
        return np.array([p.frequency_response(self._zw) for p in self.plants])

    def frequency_metrics(self, G, scan) -> dict:
        """Ms (``scan``'s refined peak, :mod:`flexid.control.frequency`) and, when a margin is constrained, the
        gain and phase margins on the grid (:func:`batch_margins`), per plant and candidate (nplants, P)."""
        out = {"sensitivity_peak": scan.ms}
        if self._margins:
            cfb = self.structure.feedback_response(G, self._zw)  # (P, W)
            mgs = [batch_margins(cfb * Gi[None, :]) for Gi in self._plants_on_grid]
            out.update({k: np.array([mg[k] for mg in mgs]) for k in ("gain_margin_db", "phase_margin_deg")})
        return out

    def _simulated(self, G, sel: np.ndarray, scan, extra=()) -> tuple[dict, np.ndarray | None]:
        """:meth:`_responses` of the candidates ``sel`` (P,) of bool and, when Ms is constrained,
        their refined Ms on every plant (nplants, P; the grid's for the others), computed with the
        jobs ``extra`` side by side on the plant threads, the longest first: the block plants'
        kernels, ``extra`` (the eigenvalue problems), the ARX kernels, the refinements."""
        idx = np.flatnonzero(sel)
        kinds = [kp.kind for kp in self._kernel_plants]
        runs = list(enumerate(self._run_jobs(G[idx], self._records()))) if idx.size else []
        freq = self._frequency
        refine = [functools.partial(freq.refine, i, G, scan, sel) for i in range(len(self.plants))] \
            if self._need_freq and idx.size else []
        keyed = ([(("run", i), job) for i, job in runs if kinds[i] == "block"]
                 + [(("extra", i), job) for i, job in enumerate(extra)]
                 + [(("run", i), job) for i, job in runs if kinds[i] != "block"]
                 + [(("ms", i), job) for i, job in enumerate(refine)])
        done = dict(zip([key for key, _ in keyed], self._tasks.map(operator.call, [job for _, job in keyed])))
        resp = self._responses(G, [done[("run", i)] for i, _ in runs], idx)
        ms = np.array([done[("ms", i)] for i in range(len(refine))]) if refine else None
        return resp, ms

    def evaluate(self, G, radius: bool = False, lean: bool = False) -> Evaluation:
        """The :class:`Evaluation` of gains ``G`` (P, ·).

        Stability: a loop the Nyquist count (:class:`flexid.control.frequency.LoopFrequency`)
        certifies stable with a finite response is stable; every other loop (counted unstable,
        count not trusted, or a non-finite response) is decided by its eigenvalues, whose spectral
        radius grades the instability. ``radius``: compute the spectral radius of every loop
        (else it is ``nan`` for the certified ones). ``lean`` (the optimisers' call): candidates
        unstable on some plant are not simulated (their costs and step metrics are ``inf``; their
        ranked value, which depends on the spectral radii alone, is the same), nor is their Ms
        refined (``inf``).
        """
        G = self.structure.gains(G)
        P = G.shape[0]
        scan = self._frequency.scan(G, self._tasks)
        nyquist = scan.valid & scan.stable
        eig = ~nyquist | bool(radius)
        rho = np.full((len(self.plants), P), np.nan)
        # lean: a candidate unstable on some plant ranks by its instability alone (2 + S/(1 + S)),
        # so its responses are not simulated (their costs and metrics are inf). Those certified
        # stable on every plant are simulated whatever the eigenvalues say: their kernel runs
        # beside the eigenvalue problems; the others once these show them stable.
        first = (~eig).all(axis=0) if lean else np.ones(P, dtype=bool)
        resp, ms = self._simulated(G, first, scan, extra=self._radius_jobs(G, eig, rho))
        simulate = ~(eig & ~(rho < 1.0)).any(axis=0) if lean else first
        rest = simulate & ~first
        if rest.any():
            more, ms_more = self._simulated(G, rest, scan)
            resp = {k: np.where(rest[None, :], more[k], v) for k, v in resp.items()}
            if ms_more is not None:
                ms = np.where(rest[None, :], ms_more, np.inf if ms is None else ms)
        if ms is not None:  # Ms refined where it can matter: the simulated candidates (lean: the others are inf)
            scan.ms = np.where(simulate[None, :], ms, np.inf)
        pc = resp["cost"]
        finite = resp["finite"] | ~simulate[None, :]
        late = nyquist & ~finite & ~eig  # certified, but the response is not finite: ask the eigenvalues
        if late.any():
            self._tasks.map(operator.call, self._radius_jobs(G, late, rho))  # rho is nan there until then
            eig = eig | late
        certified = nyquist & finite & ~late
        stable = finite & (certified | (eig & (rho < 1.0)))
        metrics = {k: resp[k] for k in ("overshoot_percent", "settling_time", "peak_torque")}
        if self._need_freq:
            metrics.update(self.frequency_metrics(G, scan))
        viol = np.zeros(P)
        cons = {name: metrics[name] for name in self.constraints}
        for name, limit in self.constraints.items():
            v = metrics[name]
            with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
                if name == "settling_time":  # never settled: past the horizon by the end error (in bands)
                    horizon = self.K * self.Ts
                    v = np.where(np.isfinite(v), v, horizon + horizon * resp["end_error"] / self.band)
                if CONSTRAINTS[name][0] == "max":
                    part = np.maximum(0.0, v / limit - 1.0)
                else:
                    part = np.where(np.isinf(v) & (v > 0), 0.0, np.maximum(0.0, (limit - v) / abs(limit)))
            viol += np.sum(np.where(np.isfinite(part), part, 1e6), axis=0)
        worst = np.max(np.where(stable, pc, np.inf), axis=0)
        instability = np.sum(np.where(certified & ~eig, 0.0, np.maximum(0.0, rho - 1.0)), axis=0)
        value = rank_value(worst, viol, stable.all(axis=0), instability)
        return Evaluation(value=value, cost=worst, plant_cost=pc, violation=viol, stable=stable,
                          spectral_radius=rho, constraints=cons, metrics=metrics)

    def __call__(self, G) -> np.ndarray:
        """The ranked values of gains ``G`` (P, ·): :meth:`evaluate` (``lean``) of the gain vectors not
        seen before, once each; a vector seen before gets its value again (a candidate's value does
        not depend on the others evaluated with it). The GA's elite and its children left unchanged
        come back: 212 of its 2 400 candidates on configs/recommended.yaml."""
        G = np.atleast_2d(np.asarray(G, dtype=float))
        self.evaluations += G.shape[0]
        keys = [row.tobytes() for row in G]
        todo: dict[bytes, int] = {}
        for i, key in enumerate(keys):
            if key not in self._ranked and key not in todo:
                todo[key] = i
        if todo:
            value = self.evaluate(G[list(todo.values())], lean=True).value
            self._ranked.update(zip(todo, value.tolist()))
        return np.array([self._ranked[key] for key in keys])
