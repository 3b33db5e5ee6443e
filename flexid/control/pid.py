"""The discrete PID of the paper's eq. 24 (MATLAB's parallel form, forward-Euler integrator and
derivative filter): its parameter checks, polynomial and transfer-function forms, and state space.

Conventions: polynomials in ascending powers of ``z⁻¹``; ``C(z) = Kp + Ki·Ts/(z − 1) +
Kd·N/(1 + N·Ts/(z − 1))``; the derivative filter's pole ``p = 1 − N·Ts`` is inside the unit
circle iff ``0 < N·Ts < 2``. See ``docs/tuning.md``.
"""

from __future__ import annotations

import numpy as np

from flexid.errors import ConfigError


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


def pid_polynomials(kp, ki, kd, N: float, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 24 as ``C = Nc/Dc`` for one or many gain triples.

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
        ``Nc = [Kp + Kd N, −Kp(1 + p) + Ki Ts − 2 Kd N, Kp p − Ki Ts p + Kd N]``, ascending in ``z⁻¹``.
    den : ndarray, shape (3,)
        ``Dc = (1 − z⁻¹)(1 − p z⁻¹) = [1, −(1 + p), p]`` with ``p = 1 − N·Ts``.
    """
    kp, ki, kd = np.broadcast_arrays(*(np.asarray(g, dtype=float) for g in (kp, ki, kd)))
    p = 1.0 - N * Ts
    kdn = kd * N
    kits = ki * Ts
    num = np.stack([kp + kdn, -kp * (1.0 + p) + kits - 2.0 * kdn, kp * p - kits * p + kdn], axis=-1)
    den = np.array([1.0, -(1.0 + p), p])
    return num, den


def pid_transfer_function(kp: float, ki: float, kd: float, N: float, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """The discrete PID of eq. 24 as ``(num, den)`` in ascending powers of ``z⁻¹`` (both length 3).

    ``C(z) = Kp + Ki·Ts/(z − 1) + Kd·N/(1 + N·Ts/(z − 1))``; ``den = [1, −(2 − N Ts), 1 − N Ts]``.
    """
    num, den = pid_polynomials(float(kp), float(ki), float(kd), N, Ts)
    return num.reshape(3), den


def gain_arrays(kp, ki, kd) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    kp, ki, kd = np.broadcast_arrays(*(np.atleast_1d(np.asarray(g, dtype=float)) for g in (kp, ki, kd)))
    return kp, ki, kd


def pid_state_space(kp: float, ki: float, kd: float, N: float, Ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """State-space realisation ``(Ac, Bc, Cc, Dc)`` of the PID of eq. 24 (error in, control out).

    ``C(z) = Kp + Ki Ts/(z − 1) + Kd N/(1 + N Ts/(z − 1))`` with state ``[ξ, η]``:
    ``ξ⁺ = ξ + Ki Ts e`` (forward-Euler integrator), ``η⁺ = p η + e`` with ``p = 1 − N Ts``
    (derivative filter, since ``(z − 1)/(z − p) = 1 − N Ts/(z − p)``), and
    ``u = ξ − Kd N² Ts η + (Kp + Kd N) e``.

    Parameters
    ----------
    kp, ki, kd : float
        Gains (1, 1/s, s) in the units of the loop (normalised here).
    N : float
        Derivative filter coefficient, 1/s.
    Ts : float
        Controller sample time, s.
    """
    p = 1.0 - N * Ts
    # With Ki = 0 there is no integrator: ξ gets no input, so it would sit as an uncontrollable
    # pole at exactly z = 1 and make every loop look marginally unstable. Park it at z = 0
    # with no output instead: the same transfer function, the same state size.
    integrating = ki != 0.0
    Ac = np.array([[1.0 if integrating else 0.0, 0.0], [0.0, p]])
    Bc = np.array([ki * Ts, 1.0])
    Cc = np.array([1.0 if integrating else 0.0, -kd * N * N * Ts])
    Dc = float(kp + kd * N)
    return Ac, Bc, Cc, Dc

