"""Closed loops of the discrete PID: around an ARX model (delta-operator realisation, poles,
step responses) and around a state-space plant such as the FD beam (ZOH at the controller
rate, physical units). Unity negative feedback, ``e = r − y``; the disturbance enters at the
plant input. See ``docs/tuning.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from math import comb

import numpy as np
from scipy.linalg import matrix_balance

from flexid.control.lti import power_minus_identity, simulate_lti, zoh_discretise
from flexid.control.pid import (
    ControllerMatrices,
    PIDStructure,
    controller_state_space,
)
from flexid.plant.base import OUTPUTS


def plant_polynomials(a, b, nk: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """ARX ``A(z⁻¹) = [1, a1…a_na]`` and ``B(z⁻¹) = [0]*nk + [b1…b_nb]`` from the coefficient lists."""
    a = np.atleast_1d(np.asarray(a, dtype=float))
    b = np.atleast_1d(np.asarray(b, dtype=float))
    if nk < 1:
        raise ValueError(f"nk must be ≥ 1 (the loop needs a strictly causal plant), got {nk}")
    return np.concatenate([[1.0], a]), np.concatenate([np.zeros(nk), b])


@dataclass(frozen=True)
class DeltaPlant:
    """The ARX plant in delta-operator state space: ``δx = A x + B v``, ``y = C x``, ``δ = (z − 1)/Ts``.

    ``x_{k+1} = x_k + Ts (A x_k + B v_k)`` reproduces the ARX difference equation exactly
    (same transfer function); ``A`` is diagonally balanced (powers of two, no rounding).
    """

    A: np.ndarray  # (n, n), 1/s
    B: np.ndarray  # (n,)
    C: np.ndarray  # (n,)
    Ts: float

    @property
    def order(self) -> int:
        return self.A.shape[0]


def plant_delta(a, b, Ts: float, nk: int = 1) -> DeltaPlant:
    """Convert the ARX plant to the delta operator exactly, then realise and balance it.

    Parameters
    ----------
    a, b : array_like
        ARX coefficients ``a1…a_na``, ``b1…b_nb``.
    Ts : float
        Sample time, s.
    nk : int
        Input delay in samples (≥ 1).

    Notes
    -----
    With ``n = max(na, nb + nk − 1)`` the plant is ``Bz(z)/Az(z)`` with ``Az(z) = zⁿ A(z⁻¹)``.
    Substituting ``z = 1 + Ts δ`` (``zᵐ = Σ_i C(m, i) Tsⁱ δⁱ``) gives the monic
    ``D(δ) = δⁿ + Σ_{i<n} d_i δⁱ``, ``d_i = Σ_j A_j C(n − j, i) / Ts^{n−i}``, and the same for
    the numerator. The sums are done in exact rational arithmetic (``fractions.Fraction``
    of the binary floats), so the delta coefficients are the correctly rounded values of
    the given model; in floating point they would cancel to noise at 20 µs.
    """
    A, B = plant_polynomials(a, b, nk)
    if not (np.isfinite(A).all() and np.isfinite(B).all()):
        raise ValueError("ARX coefficients must be finite")
    n = max(A.size, B.size) - 1
    A = np.pad(A, (0, n + 1 - A.size))
    B = np.pad(B, (0, n + 1 - B.size))
    ts = Fraction(float(Ts))
    Af = [Fraction(float(x)) for x in A]
    Bf = [Fraction(float(x)) for x in B]
    d = np.empty(n)
    beta = np.empty(n)
    for i in range(n):
        scale = ts ** (n - i)
        d[i] = float(sum(Af[j] * comb(n - j, i) for j in range(n - i + 1)) / scale)
        beta[i] = float(sum(Bf[j] * comb(n - j, i) for j in range(n - i + 1)) / scale)
    # controllable canonical form in δ, state [ξ^(n-1), …, ξ]
    Am = np.zeros((n, n))
    Am[0, :] = -d[::-1]
    Am[np.arange(1, n), np.arange(n - 1)] = 1.0
    Bv = np.zeros(n)
    Bv[0] = 1.0
    Cv = beta[::-1].copy()
    Ab, (scale, _perm) = matrix_balance(Am, permute=False, separate=True)
    return DeltaPlant(A=Ab, B=Bv / scale, C=Cv * scale, Ts=float(Ts))


def close_loop(Ap: np.ndarray, Bp: np.ndarray, Cp: np.ndarray, ctrl: ControllerMatrices,
               plant_dynamics: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Close a controller of :mod:`flexid.control.pid` around a strictly proper plant (unity feedback).

    The plant ``x⁺ = Ap x + Bp v`` (or ``δx = …``), ``y = Cp x``, with input ``v = u + d``; the
    controller ``xc⁺ = Ac xc + Bc [r, y]``, ``u = Cc xc + Dc [r, y]``. The loop, state ``[x, xc]``::

        x⁺  = (Ap + Bp Dc_y Cp) x + Bp Cc xc + Bp Dc_r r + Bp d
        xc⁺ = Bc_y Cp x + Ac xc + Bc_r r

    It is linear in the controller's matrices, so closing the loop with the parameter basis of
    :meth:`~flexid.control.pid.PIDStructure.basis` (``plant_dynamics=False`` for all but the
    constant part) gives the templates of a population's loops.

    Returns
    -------
    Acl : (P, n + nc, n + nc), Br : (P, n + nc) input column of r, Bd : (n + nc,) input column of d
        (``nc`` controller states: 2, or 4 with a notch)
    """
    Ap, Bp, Cp = (np.asarray(v, dtype=float) for v in (Ap, Bp, Cp))
    n = Ap.shape[0]
    P, nc = ctrl.D.shape[0], ctrl.A.shape[1]
    Acl = np.zeros((P, n + nc, n + nc))
    if plant_dynamics:
        Acl[:, :n, :n] = Ap[None]
    BC = np.outer(Bp, Cp)
    Acl[:, :n, :n] += BC[None] * ctrl.D[:, 1, None, None]
    Acl[:, :n, n:] = Bp[None, :, None] * ctrl.C[:, None, :]
    Acl[:, n:, :n] = ctrl.B[:, :, 1, None] * Cp[None, None, :]
    Acl[:, n:, n:] = ctrl.A
    Br = np.zeros((P, n + nc))
    Br[:, :n] = ctrl.D[:, 0, None] * Bp[None, :]
    Br[:, n:] = ctrl.B[:, :, 0]
    Bd = np.zeros(n + nc)
    Bd[:n] = Bp
    return Acl, Br, Bd


def _structure(N: float, Ts: float, structure: PIDStructure | None) -> PIDStructure:
    return PIDStructure(float(N), float(Ts)) if structure is None else structure


def _loop_delta(plant: DeltaPlant, G, s: PIDStructure, with_reference_state: bool) -> np.ndarray:
    """Closed loop in δ (:func:`close_loop` of the δ-plant and the controller's δ form), ``Acl`` (P, M, M):
    state ``X = [x_p, x_I, f]`` (+ ``r`` as a constant state, ``δr = 0``, whose column is then Br).
    """
    ctrl = s.matrices(s.delta_parameters(G), delta=True)
    Acl, Br, _ = close_loop(plant.A, plant.B, plant.C, ctrl)
    if not with_reference_state:
        return Acl
    P, M0, _ = Acl.shape
    Aug = np.zeros((P, M0 + 1, M0 + 1))
    Aug[:, :M0, :M0] = Acl
    Aug[:, :M0, M0] = Br
    return Aug


def loop_templates(plant: DeltaPlant, N: float, structure: PIDStructure | None = None) -> np.ndarray:
    """The δ-loop with the reference state as ``T0 + Σ θ_i T_i`` (``θ`` of
    :meth:`~flexid.control.pid.PIDStructure.delta_parameters`; eq. 24: ``[Kp + Kd N, Kd N, Ki]``).

    Returns ``[T0, T1, …]``, shape (1 + len(θ), M, M), ``M = n + 3``: :func:`close_loop` with the
    controller's parameter basis.
    """
    s = _structure(N, plant.Ts, structure)
    n = plant.order
    M = n + s.states + 1
    basis = s.basis(delta=True)
    T = np.zeros((len(basis), M, M))
    for i, ctrl in enumerate(basis):
        Acl, Br, _ = close_loop(plant.A, plant.B, plant.C, ctrl, plant_dynamics=(i == 0))
        T[i, : M - 1, : M - 1] = Acl[0]
        T[i, : M - 1, M - 1] = Br[0]
    return T


def closed_loop_poles(a, b, kp, ki, kd, N: float, Ts: float, nk: int = 1, structure: PIDStructure | None = None) -> np.ndarray:
    """Poles (in z) of the loop of eq. 24 around the ARX plant.

    Computed as ``z = 1 + Ts λ`` from the eigenvalues ``λ`` of the delta-operator loop (accurate
    at any sample time). For ``Ki = 0`` the integrator pole z = 1 is cancelled (unreachable
    from r and d, invisible in y) and left out. Scalar gains give shape (n + 2,) or (n + 1,)
    for Ki = 0; arrays give (P, n + 2) with nan padding in Ki = 0 rows.
    """
    scalar = np.ndim(kp) == 0 and np.ndim(ki) == 0 and np.ndim(kd) == 0
    lam = _loop_eigenvalues(plant_delta(a, b, Ts, nk), kp, ki, kd, N, structure)
    z = 1.0 + Ts * lam
    return z[0][~np.isnan(z[0])] if scalar else z


def _loop_eigenvalues(plant: DeltaPlant, kp, ki, kd, N: float, structure: PIDStructure | None = None) -> np.ndarray:
    kp, ki, kd = np.broadcast_arrays(*(np.atleast_1d(np.asarray(g, dtype=float)) for g in (kp, ki, kd)))
    # the poles depend on the feedback path only (eq. 24's, times the notch if any) for both structures
    s = PIDStructure(float(N), plant.Ts, False, None if structure is None else structure.notch)
    Acl = _loop_delta(plant, np.column_stack([kp, ki, kd]), s, with_reference_state=False)
    n = plant.order
    P, M, _ = Acl.shape
    lam = np.full((P, M), np.nan + 0j)
    integ = ki != 0
    if integ.any():
        lam[integ] = np.linalg.eigvals(Acl[integ])
    if (~integ).any():
        keep = np.r_[np.arange(n), np.arange(n + 1, M)]
        lam[~integ, : M - 1] = np.linalg.eigvals(Acl[~integ][:, keep][:, :, keep])
    return lam


def spectral_radius(a, b, kp, ki, kd, N: float, Ts: float, nk: int = 1) -> np.ndarray:
    """Largest closed-loop pole modulus, shape (P,) (≥ 1: unstable or marginal).

    ``|1 + Ts λ|² = 1 + Ts (2 Re λ + Ts |λ|²)`` is evaluated without forming ``1 + Ts λ``.
    """
    lam = _loop_eigenvalues(plant_delta(a, b, Ts, nk), kp, ki, kd, N)
    with np.errstate(invalid="ignore"):
        g = Ts * (2.0 * lam.real + Ts * np.abs(lam) ** 2)
        return np.sqrt(1.0 + np.nanmax(g, axis=1))


def step_responses_at(a, b, G, N: float, Ts: float, step: int, count: int, reference: float = 1.0, nk: int = 1,
                      structure: PIDStructure | None = None, shaper=None) -> tuple[np.ndarray, np.ndarray]:
    """Step responses at the evenly spaced samples ``k = 0, step, 2·step, …`` (``count`` of them) for a
    population of gains ``G`` (P, 3 or 4) at once, without stepping: ``y``, ``u`` (P, count).

    With the reference as a constant state each loop is ``X_{k+1} = F X_k``; ``Fˢ − I`` is formed
    once by binary powers and ``X_{(j+1)s} = X_{js} + (Fˢ − I) X_{js}``, so a 500 000-sample
    horizon costs ``count`` small matrix-vector products, batched over the loops (one δ-plant built
    once). Exact up to rounding.

    With ``shaper`` (a :class:`~flexid.control.shaping.GridShaper` on the loop's grid) the responses
    to the shaped step ``R Σ_{n_i ≤ k} A_i``: the loops start from rest and are linear, so these are
    the shaper applied to the unit-step responses on every sample (``y_k = Σ_i A_i y^{step}_{k − n_i}``,
    docs/shaping.md), then picked.
    """
    step, count = int(step), int(count)
    if shaper is not None:
        Y, U = step_responses_at(a, b, G, N, Ts, 1, (count - 1) * step + 1, reference, nk, structure)
        return shaper.apply(Y)[:, ::step], shaper.apply(U)[:, ::step]
    plant = plant_delta(a, b, Ts, nk)
    n = plant.order
    s = _structure(N, Ts, structure)
    G = s.gains(G)
    Acl = _loop_delta(plant, G, s, with_reference_state=True)
    Es = power_minus_identity(Ts * Acl, step)
    P, M = Es.shape[0], Es.shape[1]
    X = np.zeros((P, count, M))
    x = np.zeros((P, M, 1))
    x[:, M - 1] = float(reference)
    with np.errstate(over="ignore", invalid="ignore"):
        for j in range(count):
            X[:, j] = x[:, :, 0]
            x = x + Es @ x
        y = X[:, :, :n] @ plant.C
        r = X[:, :, M - 1]
        C = s.matrices(s.delta_parameters(G), delta=True)
        u = np.einsum("pkc,pc->pk", X[:, :, n:M - 1], C.C)
        if s.two_dof or s.notch is not None:
            u = u + C.D[:, 0, None] * r + C.D[:, 1, None] * y
        else:
            u = C.D[:, 0, None] * (r - y) + u
    return y, u


def arx_regressor_plant(a, b, nk: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ARX model in regressor coordinates: ``x⁺ = Ap x + Bp v``, ``y(t) = cy · x_t``.

    State ``[y(t−1) … y(t−na), v(t−1) … v(t−nb')]`` (``v`` the plant input, ``nb' = nb + nk − 1``
    with the delay as leading zero coefficients): one step *is* the ARX difference equation.
    """
    a = np.atleast_1d(np.asarray(a, dtype=float))
    bb = np.concatenate([np.zeros(int(nk) - 1), np.atleast_1d(np.asarray(b, dtype=float))])
    na, nb = a.size, bb.size
    n = na + nb
    cy = np.concatenate([-a, bb])
    Ap = np.zeros((n, n))
    Ap[0] = cy
    Ap[np.arange(1, na), np.arange(na - 1)] = 1.0  # shift the past outputs and the past inputs
    Ap[na + np.arange(1, nb), na + np.arange(nb - 1)] = 1.0
    Bp = np.zeros(n)
    Bp[na] = 1.0
    return Ap, Bp, cy


def regressor_loop(a, b, nk: int, N: float, Ts: float, G: np.ndarray,
                   structure: PIDStructure | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The PID loop around the ARX model in regressor coordinates, for a population.

    :func:`close_loop` of :func:`arx_regressor_plant` and the controller's shift-operator form
    (state ``[ξ, η]``), as ``T0 + Σ θ_i T_i`` with the z-parameters ``θ`` of
    :meth:`~flexid.control.pid.PIDStructure.z_parameters`. Every state is a past signal value,
    O(1) in normalised units: no polynomial products, no δ-coefficients (which grow like Ts^−order).

    Returns
    -------
    A : ndarray (P, n, n)
    Br : ndarray (P, n)
        Input matrix of a unit reference.
    cy : ndarray (n,)
        ``y(t) = cy · x_t``.
    """
    s = _structure(N, Ts, structure)
    Ap, Bp, cy0 = arx_regressor_plant(a, b, nk)
    basis = s.basis(delta=False)
    parts = [close_loop(Ap, Bp, cy0, ctrl, plant_dynamics=(i == 0)) for i, ctrl in enumerate(basis)]
    T, R = np.array([Acl[0] for Acl, _, _ in parts]), np.array([Br[0] for _, Br, _ in parts])
    G = s.gains(G)
    coef = np.column_stack([np.ones(len(G)), s.z_parameters(G)])
    n = T.shape[1]
    A = (coef @ T.reshape(len(basis), -1)).reshape(len(G), n, n)
    return A, coef @ R, np.concatenate([cy0, np.zeros(s.states)])


@dataclass(frozen=True)
class AugmentedLoop:
    """An augmented closed loop at the controller rate: state ``[x; ξ; η]`` (plant, controller), inputs ``[r, d]``.

    Made by :func:`build_fd_loop` (around the FD beam) and :func:`build_arx_loop` (around the ARX model,
    whose plant state is the regressor; no beam outputs, no fine rows, ``hold = 1``).

    Attributes
    ----------
    A, B : ndarray
        ``X_{j+1} = A X_j + B [r_j, d_j]``.
    outputs : dict of name -> (C, D)
        Rows at the controller samples: ``y`` (normalised tip displacement), ``u`` (PID
        output), ``torque`` (N m), and the beam outputs ``hub_angle`` (rad),
        ``tip_displacement`` (m), ``tip_deflection`` (m).
    fine : dict of name -> (C, D)
        For ``tip_deflection``: ``k`` rows, the value ``i`` FD steps into the hold interval (row 0 =
        the sample itself).
    sample_time, fd_time_step : float
        Ts and Δt, s.
    hold : int
        k = Ts / Δt.
    """

    A: np.ndarray
    B: np.ndarray
    outputs: dict
    fine: dict
    sample_time: float
    fd_time_step: float
    hold: int

    def poles(self) -> np.ndarray:
        """Closed-loop eigenvalues (in z)."""
        if not np.isfinite(self.A).all():
            return np.array([np.inf + 0j])
        return np.linalg.eigvals(self.A)

    @property
    def spectral_radius(self) -> float:
        """Largest closed-loop eigenvalue modulus (< 1: asymptotically stable)."""
        return float(np.max(np.abs(self.poles())))

    def dc_gain(self, output: str = "y") -> float:
        """Steady-state response of ``output`` to a unit reference (``C (I − A)^{-1} B_r + D_r``)."""
        C, D = self.outputs[output]
        n = self.A.shape[0]
        try:
            x = np.linalg.solve(np.eye(n) - self.A, self.B[:, 0])
        except np.linalg.LinAlgError:
            return float("nan")
        return float(C @ x + D[0])


def build_fd_loop(A: np.ndarray, B: np.ndarray, C: np.ndarray, *, fd_time_step: float, hold: int, kp: float, ki: float,
                  kd: float, N: float, u_scale: float, y_scale: float,
                  structure: PIDStructure | None = None, setpoint_weight: float = 1.0) -> AugmentedLoop:
    """Close the PID loop around the FD beam: :func:`close_loop` of the beam seen at the controller rate
    (:func:`~flexid.control.lti.zoh_discretise`, input ``u + d`` in normalised units) and the controller
    of :func:`~flexid.control.pid.controller_state_space`.

    Parameters
    ----------
    A, B, C : ndarray
        The FD beam at Δt: ``x⁺ = A x + B τ`` (τ in N m), rows of ``C`` = hub angle (rad), tip
        displacement (m, the measured one), tip deflection (m).
    fd_time_step : float
        Δt, s.
    hold : int
        k: controller sample time ``Ts = k Δt`` (zero-order hold over k FD steps).
    kp, ki, kd, N : float
        PID gains (normalised units) and derivative filter coefficient, 1/s.
    u_scale, y_scale : float
        Normalisation (physical = normalised × scale): ``τ = u_scale (u + d)``, ``y_n = y / y_scale``.
    structure : PIDStructure, optional
        Default eq. 24; a 2-DOF structure uses ``setpoint_weight`` (b).

    Returns
    -------
    AugmentedLoop
    """
    C = np.atleast_2d(np.asarray(C, dtype=float))
    if not (u_scale > 0 and y_scale > 0):
        raise ValueError(f"u_scale and y_scale must be > 0, got {u_scale}, {y_scale}")
    k = int(hold)
    Ts = k * fd_time_step
    Ad, Bd, powers, sums = zoh_discretise(A, B, k)
    s = _structure(N, Ts, structure)
    ctrl = controller_state_space(s, [[kp, ki, kd, setpoint_weight]] if s.two_dof else [[kp, ki, kd]])
    us = float(u_scale)  # τ = us (u + d)
    Cy = C[OUTPUTS.index("tip_displacement")] / y_scale  # the normalised measurement row, 1/m
    Acl, Br, Bdist = close_loop(Ad, us * Bd, Cy, ctrl)  # plant input u + d in normalised units
    z2 = np.zeros(ctrl.A.shape[1])
    u_C, u_D = np.concatenate([ctrl.D[0, 1] * Cy, ctrl.C[0]]), np.array([ctrl.D[0, 0], 0.0])
    tq_C, tq_D = us * u_C, us * (u_D + [0.0, 1.0])
    outputs = {"y": (np.concatenate([Cy, z2]), np.zeros(2)), "u": (u_C, u_D), "torque": (tq_C, tq_D)}
    for i, name in enumerate(OUTPUTS[: C.shape[0]]):
        outputs[name] = (np.concatenate([C[i], z2]), np.zeros(2))
    fine = {}
    if "tip_deflection" in outputs:  # i FD steps into the hold: c Aⁱ x_j + (c Sᵢ B) τ_j, per N m of held torque
        c = C[OUTPUTS.index("tip_deflection")]
        g = np.array([c @ SB for SB in sums])
        fine["tip_deflection"] = (np.array([np.concatenate([c @ P, z2]) for P in powers]) + np.outer(g, tq_C),
                                  np.outer(g, tq_D))
    return AugmentedLoop(A=Acl[0], B=np.column_stack([Br[0], Bdist]), outputs=outputs, fine=fine, sample_time=Ts,
                         fd_time_step=float(fd_time_step), hold=k)


def build_arx_loop(a, b, *, kp: float, ki: float, kd: float, N: float, Ts: float, u_scale: float = 1.0, nk: int = 1,
                   structure: PIDStructure | None = None, setpoint_weight: float = 1.0) -> AugmentedLoop:
    """The PID around the ARX model, as an augmented LTI system for :func:`simulate_lti`.

    The state is the ARX regressor itself, ``[y(t−1) … y(t−na), v(t−1) … v(t−nb), ξ, η]`` with
    ``v = u + d`` the plant input, so one step of the system *is* the difference equation
    ``y(t) = −Σ a_i y(t−i) + Σ b_i v(t−nk+1−i)``: no polynomial products are formed, which
    keeps 20 µs models with poles within 1e-5 of z = 1 accurate (the closed-loop polynomial
    ``Dc·A + Nc·B`` loses those digits).

    Parameters
    ----------
    a, b : array_like
        ARX coefficients ``a1 … a_na``, ``b1 … b_nb`` (normalised units).
    kp, ki, kd, N, Ts : float
        PID gains, derivative filter coefficient (1/s) and the sample time, s.
    u_scale : float
        Torque per normalised control unit (for the ``torque`` output), N m.
    nk : int
        Plant input delay, samples (≥ 1).
    structure, setpoint_weight
        As :func:`build_fd_loop`.

    Returns
    -------
    AugmentedLoop
        With outputs ``y``, ``u`` and ``torque`` (no beam outputs, ``hold = 1``).
    """

    s = _structure(N, Ts, structure)
    G = [[kp, ki, kd, setpoint_weight]] if s.two_dof else [[kp, ki, kd]]
    na, nb = np.size(a), np.size(b) + int(nk) - 1
    A3, Br, Cy = regressor_loop(a, b, nk, N, Ts, np.array(G, dtype=float), structure=s)
    A = A3[0]
    xi = na + nb
    if ki == 0.0:  # no integrator: park ξ at z = 0 with no output (as controller_state_space)
        A[xi, xi] = 0.0
        A[na, xi] = 0.0
    # v(t) = Cc xc + Dr r − Dy y(t) + d: row na of A is the controller output u as a function of x
    Dc = float(s.delta_parameters(G)[0, 0])  # Dr
    B = np.zeros((A.shape[0], 2))
    B[:, 0] = Br[0]
    B[na, 1] = 1.0
    u_C = A[na].copy()
    outputs = {
        "y": (Cy, np.zeros(2)),
        "u": (u_C, np.array([Dc, 0.0])),
        "torque": (u_scale * u_C, u_scale * np.array([Dc, 1.0])),
    }
    return AugmentedLoop(A=A, B=B, outputs=outputs, fine={}, sample_time=float(Ts), fd_time_step=float(Ts), hold=1)


@dataclass(frozen=True)
class FDLoopResponse:
    """Signals of the FD closed loop.

    Attributes
    ----------
    t : ndarray
        Controller sample times ``j Ts``, s.
    y : ndarray
        Measured tip displacement, normalised (``/ y_scale``).
    u : ndarray
        PID output (normalised control units), before the disturbance.
    torque : ndarray
        Hub torque ``u_scale (u + d)``, N m.
    hub_angle, tip_displacement, tip_deflection : ndarray
        Beam outputs at the controller samples (rad, m, m).
    t_fine : ndarray
        FD sample times ``i Δt``, s (only if requested, else empty).
    tip_deflection_fine : ndarray
        The tip deflection at every FD step (m), including between controller samples.
    spectral_radius : float
        Of the closed-loop matrix; < 1 is asymptotically stable.
    dc_gain : float
        Steady-state ``y / r`` (1 with integral action, for a stable loop).
    """

    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    torque: np.ndarray
    hub_angle: np.ndarray
    tip_displacement: np.ndarray
    tip_deflection: np.ndarray
    t_fine: np.ndarray
    tip_deflection_fine: np.ndarray
    spectral_radius: float
    dc_gain: float


def simulate_fd_loop(
    loop: AugmentedLoop, reference: np.ndarray, disturbance: np.ndarray | None = None, *, fine: bool = False
) -> FDLoopResponse:
    """Simulate an :class:`AugmentedLoop` (FD beam or ARX model) from rest.

    Parameters
    ----------
    loop : AugmentedLoop
    reference : ndarray (K,)
        ``r_j`` at the controller samples, normalised output units.
    disturbance : ndarray (K,), optional
        ``d_j`` added to the PID output (normalised control units).
    fine : bool
        Also return the tip deflection at every FD step.
    """
    r = np.asarray(reference, dtype=float)
    K = r.size
    d = np.zeros(K) if disturbance is None else np.asarray(disturbance, dtype=float)
    if d.shape != r.shape:
        raise ValueError(f"disturbance has shape {d.shape}, reference {r.shape}")
    U = np.column_stack([r, d])
    names = list(loop.outputs)
    Cs = [loop.outputs[nm][0] for nm in names]
    Ds = [loop.outputs[nm][1] for nm in names]
    # at hold = 1 the FD steps are the controller samples: a fine output's one row is its coarse row (c A⁰, no
    # torque term), so it is not simulated twice
    fine_names = [nm for nm in loop.fine if loop.hold > 1 or nm not in loop.outputs] if fine else []
    for nm in fine_names:
        Cs.extend(loop.fine[nm][0])
        Ds.extend(loop.fine[nm][1])
    Y = simulate_lti(loop.A, loop.B, np.array(Cs), np.array(Ds), U)
    out = {nm: Y[:, i] for i, nm in enumerate(names)}
    k, col = loop.hold, len(names)  # then k columns per fine output
    fine_out = {nm: out[nm] for nm in loop.fine if fine and nm not in fine_names}
    fine_out.update({nm: Y[:, col + j * k : col + (j + 1) * k].reshape(-1) for j, nm in enumerate(fine_names)})
    empty = np.zeros(0)
    return FDLoopResponse(
        t=np.arange(K) * loop.sample_time,
        y=out["y"],
        u=out["u"],
        torque=out["torque"],
        hub_angle=out.get("hub_angle", empty),
        tip_displacement=out.get("tip_displacement", empty),
        tip_deflection=out.get("tip_deflection", empty),
        t_fine=np.arange(K * k) * loop.fd_time_step if fine else empty,
        tip_deflection_fine=fine_out.get("tip_deflection", empty),
        spectral_radius=loop.spectral_radius,
        dc_gain=loop.dc_gain("y"),
    )

