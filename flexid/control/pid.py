"""The discrete PID, defined once: eq. 24 (``pid``, MATLAB's parallel form, forward-Euler integrator
and derivative filter) and its 2-DOF form (``pid2dof``: set-point weight ``b`` on the proportional
term, derivative on the measurement only).

The one definition is :class:`PIDStructure`: the controller as a two-input (``r``, ``y``) system in
the delta operator ``δ = (z − 1)/Ts`` with state ``[x_I, f]``::

    δx_I = Ki (r − y)                      forward-Euler integrator, x_I is the integral term of u
    δf   = N (c r − y − f)                 forward-Euler derivative filter
    u    = x_I − Kd N f + Dr r − Dy y      Dr = Kp b + c Kd N,  Dy = Kp + Kd N

with ``c = 1, b = 1`` for eq. 24 (derivative on the error) and ``c = 0`` for ``pid2dof``. Its
matrices are affine in a few parameters (:meth:`PIDStructure.delta_parameters`); every other
form is derived from them: the shift-operator state space (:meth:`PIDStructure.state_space`,
state ``[ξ, η] = [x_I, f/(N Ts)]``), the feedback transfer function ``C_fb`` and its polynomials
(:func:`pid_polynomials`), and the closed loops of :mod:`flexid.control.loops` (which close any
plant with these matrices). The feedback part ``C_fb`` (``u`` from ``−y``) is eq. 24's
``C(z) = Kp + Ki·Ts/(z − 1) + Kd·N/(1 + N·Ts/(z − 1))`` for both structures.

Conventions: polynomials in ascending powers of ``z⁻¹``; the derivative filter's pole
``p = 1 − N·Ts`` is inside the unit circle iff ``0 < N·Ts < 2``. See ``docs/tuning.md``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from flexid.documents import NotchDocument
from flexid.errors import ConfigError

#: controller structures (the values of ``tune.controller``) and their gain vectors
CONTROLLERS = {"pid": ("kp", "ki", "kd"), "pid2dof": ("kp", "ki", "kd", "b")}


def check_filter_coefficient(N: float, Ts: float) -> None:
    """Refuse a derivative filter whose forward-Euler pole ``1 − N·Ts`` is not strictly inside the unit circle.

    Parameters
    ----------
    N : float
        Derivative filter coefficient, 1/s.
    Ts : float
        Controller sample time, s.

    Raises
    ------
    ConfigError
        Unless ``0 < N·Ts < 2``; the message names ``tune.filter_coefficient`` and the allowed range.
    """
    N = float(N)
    Ts = float(Ts)
    if not (np.isfinite(N) and np.isfinite(Ts) and Ts > 0):
        raise ConfigError(f"tune.filter_coefficient: N = {N!r} with sample time {Ts!r} s is not a finite positive pair")
    if not 0.0 < N * Ts < 2.0:
        raise ConfigError(
            f"tune.filter_coefficient: N·Ts = {N:g} × {Ts:g} s = {N * Ts:g} is outside 0 < N·Ts < 2 "
            f"(the forward-Euler derivative filter pole 1 − N·Ts = {1 - N * Ts:g} must lie inside the unit circle); "
            f"allowed for this model's sample time: 0 < filter_coefficient < {2.0 / Ts:g} 1/s"
        )


@dataclass(frozen=True)
class ControllerMatrices:
    """A batch of controllers with inputs ``[r, y]`` and output ``u``: ``x⁺ = A x + B [r, y]``
    (or ``δx = …`` in the delta form), ``u = C x + D [r, y]``.

    Attributes
    ----------
    A : ndarray (P, 2, 2)
    B : ndarray (P, 2, 2)
        Columns: reference, measurement.
    C : ndarray (P, 2)
    D : ndarray (P, 2)
        ``[Dr, −Dy]``.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray


@dataclass(frozen=True)
class Notch:
    """A discrete notch on the measurement, ``y_f = F(z) y`` (optional element of the feedback path).

    Matched pole-zero design at ``ω0 = 2π frequency_hz``: zeros at ``exp(Ts(−ζ_z ω0 ± j ω0 √(1 − ζ_z²)))``,
    poles the same with ``ζ_p``, scaled to ``F(1) = 1`` (integral action and the DC gain kept)::

        F(z) = g (z² + c1 z + c2)/(z² + d1 z + d2)

    Realised as ``x⁺ = A x + B y``, ``y_f = C x + D y`` (controllable canonical form).
    """

    frequency_hz: float
    zeta_zero: float
    zeta_pole: float
    Ts: float

    def _quadratic(self, zeta: float) -> tuple[float, float]:
        w = 2 * np.pi * self.frequency_hz
        r = np.exp(-zeta * w * self.Ts)
        wd = w * np.sqrt(max(0.0, 1.0 - zeta * zeta))
        return -2.0 * r * np.cos(wd * self.Ts), r * r

    def coefficients(self) -> tuple[float, float, float, float, float]:
        """``(g, c1, c2, d1, d2)``."""
        c1, c2 = self._quadratic(self.zeta_zero)
        d1, d2 = self._quadratic(self.zeta_pole)
        g = (1.0 + d1 + d2) / (1.0 + c1 + c2)
        return g, c1, c2, d1, d2

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """``(A, B, C, D)``: ``F = D + C (zI − A)⁻¹ B``."""
        g, c1, c2, d1, d2 = self.coefficients()
        A = np.array([[-d1, -d2], [1.0, 0.0]])
        B = np.array([1.0, 0.0])
        C = g * np.array([c1 - d1, c2 - d2])
        return A, B, C, float(g)

    def response(self, z) -> np.ndarray:
        g, c1, c2, d1, d2 = self.coefficients()
        z = np.asarray(z, dtype=complex)
        return g * (z * z + c1 * z + c2) / (z * z + d1 * z + d2)

    def as_dict(self) -> dict:
        return {"frequency_hz": self.frequency_hz, "zeta_zero": self.zeta_zero, "zeta_pole": self.zeta_pole}

    @classmethod
    def from_document(cls, doc: NotchDocument, Ts: float) -> "Notch":
        """The notch of a read result.json's or report.json's ``notch`` at sample time ``Ts`` (s)."""
        return cls(doc.frequency_hz, doc.zeta_zero, doc.zeta_pole, float(Ts))

    @classmethod
    def from_dict(cls, d, Ts: float) -> "Notch":
        """The notch of :meth:`as_dict`'s entry ``d`` (result.json's or report.json's ``notch``) at sample time ``Ts`` (s)."""
        return cls(float(d["frequency_hz"]), float(d["zeta_zero"]), float(d["zeta_pole"]), float(Ts))


def _with_notch(M: "ControllerMatrices", notch: Notch | None, delta: bool, Ts: float) -> "ControllerMatrices":
    """The controller with the notch in front of its measurement input (states ``[pid…, notch…]``)."""
    if notch is None:
        return M
    An, Bn, Cn, Dn = notch.matrices()
    if delta:
        An, Bn = (An - np.eye(2)) / Ts, Bn / Ts
    P, k = M.D.shape[0], M.A.shape[1]
    A = np.zeros((P, k + 2, k + 2))
    A[:, :k, :k] = M.A
    A[:, :k, k:] = M.B[:, :, 1, None] * Cn[None, None, :]
    A[:, k:, k:] = An
    B = np.zeros((P, k + 2, 2))
    B[:, :k, 0] = M.B[:, :, 0]
    B[:, :k, 1] = M.B[:, :, 1] * Dn
    B[:, k:, 1] = Bn
    C = np.concatenate([M.C, M.D[:, 1, None] * Cn[None, :]], axis=1)
    D = np.column_stack([M.D[:, 0], M.D[:, 1] * Dn])
    return ControllerMatrices(A, B, C, D)


@dataclass(frozen=True)
class PIDStructure:
    """The discrete PID of eq. 24 (``two_dof = False``) or its 2-DOF form, for any number of gain vectors.

    Parameters
    ----------
    N : float
        Derivative filter coefficient, 1/s.
    Ts : float
        Controller sample time, s.
    two_dof : bool
        ``pid2dof``: gains ``[Kp, Ki, Kd, b]``, derivative on the measurement; else eq. 24, gains
        ``[Kp, Ki, Kd]``.

    Notes
    -----
    The parameters ``θ`` are the entries of the controller's matrices that depend on the gains:
    eq. 24 has ``θ = [D, Kd N, Ki]`` (``D = Dr = Dy = Kp + Kd N``); ``pid2dof`` has
    ``θ = [Dr, Dy, Kd N, Ki]`` (``Dr = Kp b``). The matrices are affine in ``θ``, so a closed loop
    around any strictly proper plant is ``T0 + Σ θ_i T_i`` with templates ``T_i`` obtained by
    closing the loop with :meth:`basis` (``flexid.control.loops``). The shift-operator
    parameters (:meth:`z_parameters`) are those of the state ``η = f/(N Ts)``:
    ``[D, Kd N² Ts, Ki Ts]`` (resp. ``[Dr, Dy, Kd N² Ts, Ki Ts]``).
    """

    N: float
    Ts: float
    two_dof: bool = False
    notch: Notch | None = None

    @classmethod
    def named(cls, controller: str, N: float, Ts: float, notch: Notch | None = None) -> "PIDStructure":
        """The structure of ``tune.controller`` (``pid`` or ``pid2dof``), optionally with a notch on the measurement."""
        if controller not in CONTROLLERS:
            raise ValueError(f"unknown controller {controller!r}; allowed: {', '.join(CONTROLLERS)}")
        return cls(float(N), float(Ts), controller == "pid2dof", notch)

    @property
    def states(self) -> int:
        """Controller states: 2 (integrator, derivative filter), + 2 with the notch."""
        return 2 if self.notch is None else 4

    @property
    def name(self) -> str:
        return "pid2dof" if self.two_dof else "pid"

    @property
    def gain_names(self) -> tuple[str, ...]:
        return CONTROLLERS[self.name]

    @property
    def pole(self) -> float:
        """The derivative filter's pole ``p = 1 − N Ts`` (in z)."""
        return 1.0 - self.N * self.Ts

    def gains(self, G) -> np.ndarray:
        """``G`` as a (P, 3) or (P, 4) float array (``b = 1`` appended to triples for ``pid2dof``)."""
        G = np.atleast_2d(np.asarray(G, dtype=float))
        if self.two_dof and G.shape[1] == 3:
            G = np.column_stack([G, np.ones(G.shape[0])])
        want = len(self.gain_names)
        if G.shape[1] != want:
            raise ValueError(f"{self.name} needs {want} gains {self.gain_names} per row, got shape {G.shape}")
        return G

    def delta_parameters(self, G) -> np.ndarray:
        """``θ`` of the delta form (see the class notes), shape (P, 3) or (P, 4)."""
        G = self.gains(G)
        kdn = G[:, 2] * self.N
        if self.two_dof:
            return np.column_stack([G[:, 0] * G[:, 3], G[:, 0] + kdn, kdn, G[:, 1]])
        return np.column_stack([G[:, 0] + kdn, kdn, G[:, 1]])

    def z_parameters(self, G) -> np.ndarray:
        """``θ`` of the shift-operator form in ``[ξ, η]``: ``Kd N → Kd N² Ts``, ``Ki → Ki Ts``."""
        G = self.gains(G)
        th = self.delta_parameters(G)
        th[:, -2] = G[:, 2] * self.N * self.N * self.Ts
        th[:, -1] = G[:, 1] * self.Ts
        return th

    def matrices(self, theta, delta: bool) -> ControllerMatrices:
        """The controller for parameters ``θ`` (P, ·): in δ (``delta``), state ``[x_I, f]`` (module docstring); else
        in the shift operator, state ``[ξ, η] = [x_I, f/(N Ts)]``, for z-parameters ``θ``.

        Shift form: ``ξ⁺ = ξ + Ki Ts (r − y)``, ``η⁺ = p η + (c r − y)``, ``u = ξ − Kd N² Ts η + Dr r − Dy y``:
        the δ form's ``I + Ts A_δ`` after the state scaling ``f = N Ts η``. θ's last two entries are ``Kd N, Ki``
        (δ) or ``Kd N² Ts, Ki Ts`` (shift); the integrator's diagonal is 0 or 1, the filter's −N or p, its
        inputs ``N (c r − y)`` or ``c r − y``.
        """
        theta = np.atleast_2d(theta)
        if self.two_dof:
            dr, dy, kd, ki = theta.T
        else:
            dr, kd, ki = theta.T
            dy = dr
        P, c = dr.size, 0.0 if self.two_dof else 1.0
        a_int, a_filter, f = (0.0, -self.N, self.N) if delta else (1.0, self.pole, 1.0)
        A = np.zeros((P, 2, 2))
        A[:, 0, 0], A[:, 1, 1] = a_int, a_filter
        B = np.zeros((P, 2, 2))
        B[:, 0, 0], B[:, 0, 1] = ki, -ki
        B[:, 1, 0], B[:, 1, 1] = c * f, -f
        C = np.column_stack([np.ones(P), -kd])
        D = np.column_stack([dr, -dy])
        return _with_notch(ControllerMatrices(A, B, C, D), self.notch, delta, self.Ts)

    def basis(self, delta: bool) -> list[ControllerMatrices]:
        """``[M(0), M(e_1) − M(0), …]`` of :meth:`matrices`: the constant part and the derivative in each
        δ-parameter (``delta``) or z-parameter."""
        m = 4 if self.two_dof else 3
        zero = self.matrices(np.zeros((1, m)), delta)
        out = [zero]
        for i in range(m):
            Mi = self.matrices(np.eye(m)[i:i + 1], delta)
            out.append(ControllerMatrices(Mi.A - zero.A, Mi.B - zero.B, Mi.C - zero.C, Mi.D - zero.D))
        return out

    def state_space(self, G) -> ControllerMatrices:
        """The shift-operator realisation for gains ``G`` (:meth:`matrices` of :meth:`z_parameters`)."""
        return self.matrices(self.z_parameters(G), delta=False)

    def feedback_residues(self, G) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``C_fb(z) = Dy + r_I/(z − 1) + r_f/(z − p)`` (``u`` from ``−y``) from :meth:`state_space`.

        ``A`` is diagonal, so the residues are ``−C_i B_{i,y}``: ``r_I = Ki Ts`` and ``r_f = −Kd N² Ts``.
        Returns ``(Dy, r_I, r_f)``, each shape (P,).
        """
        M = dataclasses.replace(self, notch=None).state_space(G)
        return -M.D[:, 1], -M.C[:, 0] * M.B[:, 0, 1], -M.C[:, 1] * M.B[:, 1, 1]

    def feedback_response(self, G, z) -> np.ndarray:
        """``C_fb(z)`` at the points ``z`` (W,), shape (P, W) (times the notch's ``F(z)`` when there is one)."""
        dy, rI, rf = self.feedback_residues(G)
        z = np.asarray(z, dtype=complex)[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            c = dy[:, None] + rI[:, None] / (z - 1.0) + rf[:, None] / (z - self.pole)
            return c if self.notch is None else c * self.notch.response(z)

    def reference_response(self, G, z) -> np.ndarray:
        """``C_ff(z)``, the transfer function from ``r`` to ``u``, at ``z`` (W,), shape (P, W)."""
        M = dataclasses.replace(self, notch=None).state_space(G)
        z = np.asarray(z, dtype=complex)[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            return (M.D[:, 0][:, None] + (M.C[:, 0] * M.B[:, 0, 0])[:, None] / (z - 1.0)
                    + (M.C[:, 1] * M.B[:, 1, 0])[:, None] / (z - self.pole))


def pid_polynomials(kp, ki, kd, N: float, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 24 as ``C = Nc/Dc`` for one or many gain triples, from :meth:`PIDStructure.feedback_residues`.

    Parameters
    ----------
    kp, ki, kd : float or array_like
        Proportional (1), integral (1/s) and derivative (s) gains, in the plant's units.
    N : float
        Derivative filter coefficient, 1/s.
    Ts : float
        Sample time, s.

    Returns
    -------
    num : ndarray, shape (..., 3)
        ``Nc = Dy (1 − z⁻¹)(1 − p z⁻¹) + r_I z⁻¹ (1 − p z⁻¹) + r_f z⁻¹ (1 − z⁻¹)``, ascending in ``z⁻¹``
        (``= [Kp + Kd N, −Kp(1 + p) + Ki Ts − 2 Kd N, Kp p − Ki Ts p + Kd N]``).
    den : ndarray, shape (3,)
        ``Dc = (1 − z⁻¹)(1 − p z⁻¹) = [1, −(1 + p), p]`` with ``p = 1 − N·Ts``.
    """
    kp, ki, kd = np.broadcast_arrays(*(np.asarray(g, dtype=float) for g in (kp, ki, kd)))
    shape = kp.shape
    s = PIDStructure(float(N), float(Ts))
    dy, rI, rf = s.feedback_residues(np.column_stack([kp.ravel(), ki.ravel(), kd.ravel()]))
    p = s.pole
    num = np.stack([dy, -dy * (1.0 + p) + rI + rf, dy * p - rI * p - rf], axis=-1)
    den = np.array([1.0, -(1.0 + p), p])
    return num.reshape(shape + (3,)), den


def pid_transfer_function(kp: float, ki: float, kd: float, N: float, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """The discrete PID of eq. 24 as ``(num, den)`` in ascending powers of ``z⁻¹`` (both length 3)."""
    num, den = pid_polynomials(float(kp), float(ki), float(kd), N, Ts)
    return num.reshape(3), den


def controller_state_space(structure: PIDStructure, gains) -> ControllerMatrices:
    """Two-input realisation of controllers (P, ·), the idle integrator of those with ``Ki = 0`` parked at z = 0
    (its pole z = 1 is cancelled: unreachable from r and y, invisible in u)."""
    M = structure.state_space(gains)
    idle = structure.gains(gains)[:, 1] == 0.0
    if idle.any():
        A, C = M.A.copy(), M.C.copy()
        A[idle, 0, 0] = 0.0
        C[idle, 0] = 0.0
        M = ControllerMatrices(A, M.B, C, M.D)
    return M
