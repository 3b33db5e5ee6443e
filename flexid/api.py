"""Python access to a run folder: the identified model, the tuned controllers, the signals.

::

    from flexid.api import open_run

    run = open_run("runs/recommended")          # or open_run("configs/recommended.yaml")
    run.status()                                # {"simulate": StageStatus("current"), ...}
    G = run.model.to_dlti()                     # scipy.signal.dlti, normalised units
    G_m = run.model.to_dlti(physical=True)      # m per N m (tip displacement per hub torque)
    C = run.controllers["ga"].to_control()      # python-control TransferFunction, eq. 24, dt = Ts
    C_r, C_y = run.controllers["ga"].to_control_2dof()   # u = C_r r − C_y y (pid2dof, notch)
    run.controllers["ga"].feasible              # False: least-violating, constraints not met
    run.signals.t, run.signals.torque           # numpy arrays of simulate/signals.mcap

Everything is read lazily from the artifacts of docs/contract.md §3, so a run with only
``simulate`` done opens, and asking for ``run.model`` then raises :class:`MissingStageError`
naming the command that makes it. An artifact of a stage that is not current (:meth:`Run.status`:
``stale`` when a file changed since its stage ran, or, if the run was opened from its config file,
when the config section changed) is served with a :class:`StaleArtifactWarning`, or refused with
an :class:`~flexid.errors.UpstreamError` by ``open_run(..., strict=True)``.

Units: the model and the gains act on normalised signals ``u/u_scale`` (torque, N m) and
``y/y_scale`` (the identified output, m for the tip displacement), as the stages use them
(docs/contract.md §2, ``identify.normalize``). The physical plant is ``(y_scale/u_scale)·G``; the
physical controller (N m per m) is ``(u_scale/y_scale)·C``.
"""

from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from flexid import documents
from flexid.control.constraints import holds
from flexid.errors import UpstreamError
from flexid.store import catalog
from flexid.store.documents import read_document
from flexid.store.encoding import from_json_float
from flexid.store.folder import RunFolder, StageStatus, stage_status

__all__ = ["Controller", "MissingStageError", "Model", "Run", "Signals", "StaleArtifactWarning", "is_run_folder",
           "open_run"]

#: stages (and ``export``, made on request) whose status :meth:`Run.status` reports, in pipeline order
STATUS_STAGES = tuple(catalog.STAGES)

#: short names of the tune.constraints keys, as ``flexid show``/``runs``/``export`` print them
CONSTRAINT_LABELS = {"overshoot_percent": "overshoot", "settling_time": "settling", "peak_torque": "peak torque",
                     "sensitivity_peak": "Ms", "gain_margin_db": "GM", "phase_margin_deg": "PM"}


class MissingStageError(UpstreamError):
    """An artifact that a property needs has not been made (its stage has not run, or failed)."""


class StaleArtifactWarning(UserWarning):
    """An artifact was read from a stage that is not current (stale, or failed): rerun the command it names."""


def _control():
    try:
        import control
    except ImportError as exc:
        raise ImportError("python-control is not installed; install the optional extra: pip install 'flexid[control]' "
                          "(or pip install 'control>=0.10')") from exc
    return control


@dataclass(frozen=True)
class Model:
    """The ARX model of ``identify/model.json``: ``A(q) y(t) = B(q) u(t) + e(t)`` (docs/contract.md §2.1, §4).

    ``A(z⁻¹) = 1 + a1 z⁻¹ + … + a_na z⁻ⁿᵃ``; ``b[j]`` multiplies ``u(t − nk − j)``, j = 0…nb−1,
    i.e. ``B(z⁻¹) = z⁻ⁿᵏ (b[0] + b[1] z⁻¹ + …)``. Coefficients are in normalised units.

    Attributes
    ----------
    a, b : ndarray
        ``a1…a_na`` (the full A, integrators expanded) and ``b[0]…b[nb−1]``.
    nk : int
        Input delay, samples.
    Ts : float
        Sample time, s.
    na, nb, order : int
        Degrees of A and B, and the selected order of the identify sweep.
    u_scale, y_scale : float
        Normalisation of the input (N m) and the output (its unit, m for the tip): 1 when off.
    structure : dict or None
        ``{output, delay, integrators}`` when model.json has it.
    poles : ndarray of complex
        The poles model.json lists (roots of A).
    raw : dict
        The whole model.json.
    document : flexid.documents.Model
        The validated model.json (typed: ``document.validation.fit_percent``, ``document.units`` ...).
    """

    a: np.ndarray
    b: np.ndarray
    nk: int
    Ts: float
    na: int
    nb: int
    order: int
    u_scale: float
    y_scale: float
    structure: dict | None
    poles: np.ndarray
    raw: dict = field(repr=False)
    document: documents.Model | None = field(default=None, repr=False, compare=False)

    @classmethod
    def from_document(cls, doc: documents.Model, raw: dict | None = None) -> "Model":
        """From the validated ``identify/model.json`` (:class:`flexid.documents.Model`); ``raw``: its dict."""
        structure = None if doc.structure is None else doc.structure.model_dump(mode="json", exclude_unset=True)
        return cls(a=np.array(doc.a, dtype=float), b=np.array(doc.b, dtype=float), nk=doc.nk, Ts=doc.sample_time,
                   na=doc.na, nb=doc.nb, order=doc.order, u_scale=doc.normalization.u_scale,
                   y_scale=doc.normalization.y_scale, structure=structure,
                   poles=np.array([complex(re, im) for re, im in doc.poles], dtype=complex),
                   raw=raw if raw is not None else doc.model_dump(mode="json"), document=doc)

    @property
    def gain_scale(self) -> float:
        """``y_scale/u_scale``: the physical plant is this times the normalised one (output unit per N m)."""
        return self.y_scale / self.u_scale

    def polynomials(self, physical: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """``(num, den)`` of ``G(z) = B/A`` in descending powers of z, of equal length.

        ``den = [1, a1, …, a_na, 0…]`` and ``num = [0]*nk + [b…] + [0…]``, both padded to
        ``max(na, nk + nb − 1) + 1`` (multiplying ``B(z⁻¹)/A(z⁻¹)`` by ``zⁿ`` top and bottom).
        ``physical=True`` scales ``num`` by ``y_scale/u_scale``.
        """
        A = np.concatenate([[1.0], self.a])
        B = np.concatenate([np.zeros(self.nk), self.b])
        n = max(A.size, B.size)
        A = np.pad(A, (0, n - A.size))
        B = np.pad(B, (0, n - B.size))
        return (B * self.gain_scale if physical else B), A

    def to_dlti(self, physical: bool = False):
        """The model as :class:`scipy.signal.dlti` with ``dt = Ts``.

        Parameters
        ----------
        physical : bool
            False (default): normalised units, the plant the controllers were tuned on.
            True: physical units, output unit per N m (``y_scale/u_scale`` times the normalised gain).
        """
        from scipy.signal import dlti

        num, den = self.polynomials(physical)
        # the delay's exact leading zeros go (scipy would drop them too, with a BadCoefficients warning)
        return dlti(np.trim_zeros(num, "f") if num.any() else num, den, dt=self.Ts)

    def to_control(self, physical: bool = False):
        """The model as a python-control ``TransferFunction`` with ``dt = Ts`` (needs ``flexid[control]``)."""
        return _control().tf(*self.polynomials(physical), self.Ts)


@dataclass(frozen=True)
class Controller:
    """One tuned controller of ``tune/result.json`` (docs/contract.md §4, eq. 24; ``pid2dof`` when ``b`` is set).

    Attributes
    ----------
    name : str
        The optimiser that tuned it (``ga``, ``pso``, ``de``).
    kp, ki, kd : float
        Gains in normalised units: Kp (1), Ki (1/s), Kd (s).
    b : float or None
        Set-point weight of the 2-DOF PID; None for eq. 24 (which is b = 1).
    N : float
        Derivative filter coefficient, 1/s.
    Ts : float
        Sample time, s.
    cost : float
        The tuning cost (eq. 25 or the configured one); inf for an unstable loop.
    raw : dict
        The optimiser's whole entry of result.json.
    controller : str
        ``tune.controller``: ``pid`` (eq. 24) or ``pid2dof``.
    feasible : bool or None
        Whether every ``tune.constraints`` limit held on every tuning plant; None for a run
        without constraints. An infeasible controller is the least-violating candidate.
    constraints : dict or None
        ``constraint → tuning plant → value`` (result.json's entry), when the run has constraints.
    constraint_limits : dict or None
        ``constraint → limit`` (result.json's ``constraint_limits``).
    notch : dict or None
        The notch on the measurement (result.json ``notch``: frequency_hz, zeta_zero, zeta_pole).
    at_bounds : tuple of str
        The gains that ended on a bound of the search box (:func:`flexid.optim.base.at_bound`).
    shaper : dict or None
        The input shaper on the reference (result.json ``shaper``, ``tune.shaper``): ``samples`` (delays on
        the controller grid) and ``amplitudes``; None without one. See :meth:`to_control_shaper`.
    """

    name: str
    kp: float
    ki: float
    kd: float
    b: float | None
    N: float
    Ts: float
    cost: float
    raw: dict = field(repr=False)
    notch: dict | None = None
    controller: str = "pid"
    feasible: bool | None = None
    constraints: dict | None = field(default=None, repr=False)
    constraint_limits: dict | None = field(default=None, repr=False)
    at_bounds: tuple[str, ...] = ()
    shaper: dict | None = field(default=None, repr=False)

    @property
    def infeasibility(self) -> str | None:
        """``"infeasible: Ms"`` (the violated constraints, short names) for an infeasible controller, else None."""
        if self.feasible is not False:
            return None
        names = [CONSTRAINT_LABELS.get(n, n) for n in self.violated]
        return "infeasible" + (f": {', '.join(names)}" if names else "")

    @property
    def violated(self) -> list[str]:
        """The constraints whose limit fails on at least one tuning plant (empty when feasible or unconstrained).

        Each limit's sense (margins are lower limits, the others upper ones) is
        :data:`flexid.control.constraints.CONSTRAINTS`'.
        """
        measured = self.constraints or {}
        return [name for name, limit in (self.constraint_limits or {}).items()
                if not all(holds(name, from_json_float(v), float(limit)) for v in (measured.get(name) or {}).values())]

    def notch_polynomials(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(num, den)`` of the notch ``F(z)`` in descending powers of z (None without a notch)."""
        if not self.notch:
            return None
        from flexid.control.pid import Notch

        g, c1, c2, d1, d2 = Notch.from_dict(self.notch, self.Ts).coefficients()
        return g * np.array([1.0, c1, c2]), np.array([1.0, d1, d2])

    def polynomials(self) -> tuple[np.ndarray, np.ndarray]:
        """``(num, den)`` of the feedback part ``C(z)`` (eq. 24), descending powers of z, both length 3.

        From :func:`flexid.control.pid.pid_transfer_function` (ascending in ``z⁻¹``, both of length 3, so
        multiplying by ``z²`` makes them the descending-z coefficients unchanged).
        """
        from flexid.control.pid import pid_transfer_function

        return pid_transfer_function(self.kp, self.ki, self.kd, self.N, self.Ts)

    def to_control(self):
        """``C(z) = Kp + Ki·Ts/(z − 1) + Kd·N/(1 + N·Ts/(z − 1))`` as python-control ``TransferFunction``.

        For a 2-DOF PID this is the feedback part ``C_fb`` (acting on ``−y``); the set-point
        weight ``b`` only changes the path from the reference. With a notch on the measurement the
        feedback part is ``C(z) F(z)``. Needs ``flexid[control]``.
        """
        control = _control()
        C = control.tf(*self.polynomials(), self.Ts)
        nf = self.notch_polynomials()
        return C if nf is None else C * control.tf(*nf, self.Ts)

    def reference_polynomials(self) -> tuple[np.ndarray, np.ndarray]:
        """``(num, den)`` of ``C_r(z)``, the path from the reference ``r`` to ``u``, descending powers of z.

        ``pid2dof`` (docs/contract.md §4): ``C_r = Kp·b + Ki·Ts/(z − 1)`` (no derivative of ``r``);
        eq. 24: ``C_r = C(z)``, the feedback part without the notch.
        """
        if self.controller != "pid2dof":
            return self.polynomials()
        b = 1.0 if self.b is None else self.b
        return np.array([self.kp * b, self.ki * self.Ts - self.kp * b]), np.array([1.0, -1.0])

    def shaper_polynomials(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(num, den)`` of the shaper ``S(z) = Σ A_i z^−n_i`` in descending powers of z (None without one).

        ``num[n_i] = A_i`` (a FIR of length ``max n_i + 1``), ``den = [1, 0, …, 0]`` of the same length.
        """
        if not self.shaper:
            return None
        samples = np.asarray(self.shaper["samples"], dtype=np.int64)
        num = np.zeros(int(samples.max()) + 1)
        np.add.at(num, samples, np.asarray(self.shaper["amplitudes"], dtype=float))
        return num, np.r_[1.0, np.zeros(num.size - 1)]

    def to_control_shaper(self):
        """The reference shaper ``S(z)`` as python-control ``TransferFunction`` (None without ``tune.shaper``).

        With a shaper the stages close ``u = C_r S r − C_y y``: the step response is
        ``S C_r G / (1 + G C_y)``, in python-control ``S * C_r * control.feedback(G, C_y)`` (report.json's
        step metrics; its ``unshaped`` entry is the loop without ``S``). Needs ``flexid[control]``.
        """
        control = _control()
        poly = self.shaper_polynomials()
        return None if poly is None else control.tf(poly[0], poly[1], self.Ts)

    def to_control_2dof(self):
        """``(C_r, C_y)`` as python-control ``TransferFunction`` s: ``u = C_r r − C_y y``.

        ``C_y`` is :meth:`to_control` (``C(z)``, times the notch ``F(z)`` when there is one: the
        notch filters the measurement only); ``C_r`` is :meth:`reference_polynomials`. The
        closed loop from ``r`` to ``y`` around a plant ``G`` is ``G C_r / (1 + G C_y)``, in
        python-control ``C_r * control.feedback(G, C_y)``; with ``tune.shaper`` the reference is shaped
        first (:meth:`to_control_shaper`). Needs ``flexid[control]``.
        """
        return _control().tf(*self.reference_polynomials(), self.Ts), self.to_control()


class Signals:
    """The columns of ``simulate/signals.mcap`` (topic ``/signals``) as numpy arrays, read on first use.

    Attributes ``t`` (s), ``torque`` (N m), ``hub_angle`` (rad), ``tip_displacement`` and
    ``tip_deflection`` (m); ``sample_time`` (s); ``names`` lists the columns. ``signals[name]``
    works too.
    """

    def __init__(self, path: Path, command: str | None, check=None):
        self._path = path
        self._command = command
        self._check = check  # called before the file is read (Run: is simulate current?)
        self._data: dict | None = None

    def _load(self) -> dict:
        if self._data is None:
            from flexid.store.mcap import McapSource, read_signals

            if not self._path.is_file():
                raise MissingStageError(f"{self._path}: missing", self._command)
            if self._check is not None:
                self._check()
            self._data = read_signals(McapSource(self._path, self._command), "/signals")
        return self._data

    @property
    def names(self) -> list[str]:
        return [k for k in self._load() if k != "sample_time"]

    @property
    def sample_time(self) -> float:
        return float(self._load()["sample_time"])

    def __getitem__(self, name: str) -> np.ndarray:
        data = self._load()
        if name == "sample_time" or name not in data:
            raise KeyError(f"{self._path}: no signal {name!r} (it has: {', '.join(self.names)})")
        return data[name]

    def __getattr__(self, name: str) -> np.ndarray:
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            return self[name]
        except KeyError as exc:
            raise AttributeError(str(exc)) from None

    def __repr__(self) -> str:
        return f"Signals({self._path}{', not loaded' if self._data is None else ''})"


def _callers_level() -> int:
    """``warnings.warn``'s stacklevel, from its caller, of the first frame outside flexid (and functools, whose
    ``cached_property`` calls a property): a warning names the line of the user's script that read the artifact."""
    frame, level = sys._getframe(1), 1
    while frame is not None and frame.f_globals.get("__name__", "").partition(".")[0] in ("flexid", "functools"):
        frame, level = frame.f_back, level + 1
    return level


class Run:
    """One run folder, ``<runs_dir>/<name>/``; see the module docstring. Made by :func:`open_run`.

    ``on_stale``: what reading an artifact of a stage that is not current does: ``"warn"``
    (a :class:`StaleArtifactWarning`), ``"error"`` (an :class:`UpstreamError`) or ``"ignore"``
    (``flexid runs`` and ``show``, which print the status themselves).
    """

    def __init__(self, folder: RunFolder, config: Any | None = None, on_stale: str = "ignore"):
        if on_stale not in ("warn", "error", "ignore"):
            raise ValueError(f"on_stale must be 'warn', 'error' or 'ignore', not {on_stale!r}")
        self.folder = folder
        self.config = config
        self.on_stale = on_stale
        self._checked: set[str] = set()
        self._documents: dict[tuple[str, str], tuple] = {}  # (stage, key) -> (dict, model), read once

    @property
    def root(self) -> Path:
        return self.folder.root

    @property
    def name(self) -> str:
        return self.folder.name

    def __repr__(self) -> str:
        return f"Run({str(self.root)!r})"

    # ------------------------------------------------------------------ stage state

    def status(self) -> dict[str, StageStatus]:
        """Each stage's :class:`~flexid.store.folder.StageStatus` (current / stale / missing / failed / running)."""
        return {s: stage_status(self.folder, s, self.config) for s in STATUS_STAGES
                if s not in catalog.SOURCES or s == self.source}  # simulate or ingest: the run's own first stage

    def command(self, stage: str) -> str:
        """The command that (re)makes ``stage``."""
        return self.folder.command(stage)

    def _check_current(self, stage: str) -> None:
        """Warn about (or refuse) reading ``stage``'s artifacts when it is stale or failed (once per stage)."""
        if self.on_stale == "ignore" or stage in self._checked:
            return
        st = stage_status(self.folder, stage, self.config)
        if st.status in ("stale", "failed"):
            message = f"{self.folder.stage_dir(stage)}: {stage} is {st.status} ({st.reason})"
            if self.on_stale == "error":
                raise UpstreamError(message, self.command("run"))
            warnings.warn(f"{message}; its artifacts may not belong to this run: {self.command('run')}",
                          StaleArtifactWarning, stacklevel=_callers_level())
        self._checked.add(stage)

    def document(self, stage: str, key: str):
        """``(dict, model)`` of a JSON artifact (:func:`flexid.store.documents.read_document`), read once."""
        if (stage, key) not in self._documents:
            path = self.folder.path(stage, key)
            if path.is_file():
                self._check_current(stage)
            self._documents[stage, key] = read_document(path, stage, key, self.command(stage), missing=MissingStageError)
        return self._documents[stage, key]

    # ------------------------------------------------------------------ artifacts

    @property
    def summary(self) -> dict:
        """``simulate/summary.json``, or ``ingest/summary.json`` for a recording (:attr:`source`)."""
        return self.document(self.source, "summary")[0]

    @property
    def summary_document(self) -> documents.Summary | documents.Recording:
        """:attr:`summary` validated and typed: :class:`flexid.documents.Summary` (simulate) or
        :class:`flexid.documents.Recording` (ingest)."""
        return self.document(self.source, "summary")[1]

    @cached_property
    def model_json(self) -> dict:
        """``identify/model.json`` as a dict."""
        return self.model.raw

    @property
    def result(self) -> dict:
        """``tune/result.json`` as a dict."""
        return self.document("tune", "result")[0]

    @property
    def result_document(self) -> documents.Result:
        """``tune/result.json``, validated and typed (:class:`flexid.documents.Result`, one field per optimiser)."""
        return self.document("tune", "result")[1]

    @property
    def report(self) -> dict:
        """``evaluate/report.json`` as a dict."""
        return self.document("evaluate", "report")[0]

    @property
    def report_document(self) -> documents.Report:
        """``evaluate/report.json``, validated and typed (:class:`flexid.documents.Report`)."""
        return self.document("evaluate", "report")[1]

    @property
    def adapt_report(self) -> dict:
        """``adapt/report.json`` as a dict (a config with ``adapt:``; docs/adaptive.md)."""
        return self.document("adapt", "report")[0]

    @property
    def adapt_report_document(self) -> documents.AdaptReport:
        """``adapt/report.json``, validated and typed (:class:`flexid.documents.AdaptReport`, the keys ``flexid show`` reads)."""
        return self.document("adapt", "report")[1]

    @property
    def report_md(self) -> str:
        """``evaluate/report.md``."""
        path = self.folder.path("evaluate", "report_md")
        if not path.is_file():
            raise MissingStageError(f"{path}: missing (evaluate has not run)", self.command("evaluate"))
        self._check_current("evaluate")
        return path.read_text(encoding="utf-8")

    @cached_property
    def model(self) -> Model:
        """The selected ARX model of ``identify/model.json``."""
        raw, doc = self.document("identify", "model")
        return Model.from_document(doc, raw)

    @cached_property
    def controllers(self) -> dict[str, Controller]:
        """Optimiser name → :class:`Controller`, for every optimiser in ``tune/result.json``, in config order."""
        doc, result = self.document("tune", "result")
        limits = result.constraint_limits or None
        notch = None if result.notch is None else result.notch.model_dump(mode="json", exclude_unset=True)
        shaper = None if result.shaper is None else result.shaper.model_dump(mode="json")
        out = {}
        for name, c in result.controllers().items():
            out[name] = Controller(
                name=name, kp=c.kp, ki=c.ki, kd=c.kd, b=c.b, N=result.filter_coefficient, Ts=result.sample_time,
                # null: no stable loop was found, whose cost is +inf (docs/contract.md §4)
                cost=float("inf") if c.cost is None else c.cost, raw=doc[name], notch=notch, controller=result.controller,
                # unconstrained runs record feasible: true too; here that is None (nothing to meet)
                feasible=None if not limits else c.feasible, constraints=c.constraints, constraint_limits=limits,
                at_bounds=tuple(c.at_bounds), shaper=shaper,
            )
        # in the order the config listed them (the tune manifest records it); result.json sorts its keys
        manifest = self.folder.load_manifest("tune")[0] or {}
        listed = ((manifest.get("config") or {}).get("tune") or {}).get("optimizers") or []
        if (why := result.missing(listed)) is not None:
            raise UpstreamError(f"{self.folder.path('tune', 'result')}: {why}", self.command("tune"))
        order = [n for n in listed if n in out] + [n for n in out if n not in listed]
        return {n: out[n] for n in order}

    @property
    def source(self) -> str:
        """The stage that made the run's signals: ``simulate``, or ``ingest`` for a recording (issue 23)."""
        return catalog.source_of(self.config, self.folder.root)

    @cached_property
    def signals(self) -> Signals:
        """The signals (``simulate/signals.mcap``, or ``ingest/`` for a recording), loaded on first access of a column."""
        src = self.source
        return Signals(self.folder.path(src, "signals"), self.command(src), lambda: self._check_current(src))

    @cached_property
    def validation_signals(self) -> Signals:
        """The validation experiment (``simulate/validation.mcap``, only when ``simulate.validation`` is set; or ingest's)."""
        src = self.source
        return Signals(self.folder.path(src, "validation"), self.command(src), lambda: self._check_current(src))


def is_run_folder(path: Path) -> bool:
    """Whether ``path`` holds a stage folder, or the temporary folder of a stage being built
    (a new run's first stage: ``.simulate.tmp-*``, before anything was committed)."""
    return any((path / stage).is_dir() or any(p.is_dir() for p in path.glob(f".{stage}.tmp-*"))
               for stage in STATUS_STAGES)


def open_run(path: str | Path, runs_dir: str | Path = "runs", strict: bool = False, warn_stale: bool = True) -> Run:
    """Open a run folder for reading.

    Parameters
    ----------
    path : str or Path
        A run folder (``runs/<name>``, the one holding ``simulate/``, ``identify/``…), or a
        config file (``.yaml``/``.yml``): then the run is ``runs_dir/<name>`` as the CLI
        resolves it, and :meth:`Run.status` also checks each stage's config section.
    runs_dir : str or Path
        Only with a config file: the ``--runs-dir`` the run was made with.
    strict : bool
        Refuse (:class:`~flexid.errors.UpstreamError`) to read an artifact of a stage that is
        stale or failed; by default it is read with a :class:`StaleArtifactWarning`.
    warn_stale : bool
        False: read such artifacts silently (``flexid runs`` shows the status beside them).

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist (a config file or a run folder), is a folder that holds no stage
        folder, or is a config file whose run folder is not in ``runs_dir``.
    flexid.errors.ConfigError
        A config file that does not load.
    """
    on_stale = "error" if strict else ("warn" if warn_stale else "ignore")
    path = Path(path)
    if path.is_file() and path.suffix.lower() in (".yaml", ".yml"):
        from flexid.settings import load_config

        config, _text = load_config(path)
        runs_dir = Path(runs_dir)
        folder = RunFolder(runs_dir, config.name, path, default_runs_dir=(runs_dir == Path("runs")))
        if not folder.root.is_dir():
            raise FileNotFoundError(f"{folder.root}: no such run folder (the run of {path}; "
                                    f"make it with: {folder.command('run')})")
        return Run(folder, config, on_stale)
    if not path.is_dir():
        if path.suffix.lower() in (".yaml", ".yml"):
            raise FileNotFoundError(f"{path}: config file not found")
        raise FileNotFoundError(f"{path}: no such run folder")
    if not is_run_folder(path):
        raise FileNotFoundError(f"{path}: not a run folder (no {', '.join(s + '/' for s in STATUS_STAGES)})")
    path = path.resolve() if path.name in ("", ".", "..") else path
    return Run(RunFolder(path.parent, path.name, Path("CONFIG"), default_runs_dir=(path.parent == Path("runs"))),
               on_stale=on_stale)
