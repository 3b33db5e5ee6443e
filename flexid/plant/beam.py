"""Finite-difference model of the hub–beam–payload system (docs/contract.md §4, paper Sec. 2.1, eq. 2).

Pure numerical core: numpy/scipy only, no file I/O, no config objects, SI units.

The physics (paper eq. 2, total displacement ``y(x, t) = xθ(t) + w(x, t)``, eq. 1)::

    EI y'''' + ρA ÿ = 0                    0 < x < L
    y(0) = 0,  y'(0) = θ                   beam clamped to the hub, hub pinned
    I_h θ̈ − EI y''(0) = τ                  hub: torque and bending moment at the root
    EI y''(L) = 0,  M_p ÿ(L) = EI y'''(L)  free tip carrying a point mass

Space: nodes ``x_i = iΔx``, ``Δx = L/n``; the five-point stencil of ``y''''`` with ghost nodes
``y₋₁ = y₁ − 2Δxθ``, ``y_{n+1} = 2y_n − y_{n−1}``,
``y_{n+2} = 4y_n − 4y_{n−1} + y_{n−2} + (2Δx³M_p/EI) ÿ_n`` (derived in ``docs/beam_fd.md``).
This gives ``M q̈ + K q = F τ`` with a diagonal (lumped, trapezoidal) mass matrix ``M``, a
symmetric banded stiffness ``K`` and generalised coordinates (the *DOF ordering* used
everywhere in this module)::

    q = [θ, y_1, y_2, ..., y_n]      (rad, then m; y_0 = 0 is not a DOF)

Time: Tokhi's explicit central differences, ``Y_{j+1} = 2Y_j − Y_{j−1} − Δt² M⁻¹K Y_j + Δt² M⁻¹F τ_j``,
i.e. ``Y_{j+1} = −Y_{j−1} − λ²S Y_j + (Δt²/I_h)·τ_j e_θ`` with ``λ² = EIΔt²/(ρAΔx⁴)``. With modal
damping ``C = MΦ diag(2ζω) ΦᵀM`` (rigid mode undamped) the velocity is centred too,
``(M + ΔtC/2) Y_{j+1} = (2M − Δt²K) Y_j − (M − ΔtC/2) Y_{j−1} + Δt² F τ_j``.

Simulation runs in modal coordinates ``q = Φη`` (``ΦᵀMΦ = I``), where the recursion above
splits *exactly* into one scalar second-order recursion per mode, each run in compiled code
(LAPACK's banded triangular solve ``dtbtrs``); :meth:`FDModel.state_space` gives the same scheme as a
discrete LTI system, in physical or modal coordinates. Stability needs λ² ≤ 1/4 *and* Δt·ω_max < 2
(the hub row can be the stiffest, see :func:`max_stable_time_step`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexid.errors import ConfigError
from flexid.plant.base import DiscreteStateSpace

#: Tokhi's explicit scheme is stable for λ² = EIΔt²/(ρAΔx⁴) ≤ 1/4 (interior rows).
LAMBDA_SQUARED_LIMIT = 0.25


class UnstableTimeStepError(ConfigError):
    """The time step makes the explicit scheme unstable (a user error: exit code 2)."""


@dataclass(frozen=True)
class BeamProperties:
    """Uniform Euler–Bernoulli beam on a pinned hub, with an optional tip payload.

    Parameters
    ----------
    length : float
        Beam length L, m.
    flexural_rigidity : float
        EI, N m².
    mass_per_length : float
        ρA, kg/m (the paper's ρ).
    hub_inertia : float
        I_h, kg m² (> 0).
    payload_mass : float, optional
        Point mass at the tip M_p, kg (≥ 0).
    """

    length: float
    flexural_rigidity: float
    mass_per_length: float
    hub_inertia: float
    payload_mass: float = 0.0

    def __post_init__(self) -> None:
        for name in ("length", "flexural_rigidity", "mass_per_length", "hub_inertia"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v!r}")
        if not (math.isfinite(self.payload_mass) and self.payload_mass >= 0):
            raise ValueError(f"payload_mass must be finite and ≥ 0, got {self.payload_mass!r}")

    @property
    def rigid_body_inertia(self) -> float:
        """J_total = I_h + ρA L³/3 + M_p L², kg m² (inertia of the undeformed system about the hub)."""
        L = self.length
        return self.hub_inertia + self.mass_per_length * L**3 / 3.0 + self.payload_mass * L**2


def lambda_squared(props: BeamProperties, sections: int, time_step: float) -> float:
    """λ² = EIΔt²/(ρAΔx⁴) of the explicit scheme, dimensionless."""
    dx = props.length / sections
    return props.flexural_rigidity * time_step**2 / (props.mass_per_length * dx**4)


def fd_matrices(props: BeamProperties, sections: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lumped mass, stiffness and torque-input matrices of the semi-discrete model ``M q̈ + K q = F τ``.

    Parameters
    ----------
    props : BeamProperties
        The beam.
    sections : int
        Number of FD segments n (≥ 4); DOFs ``q = [θ, y_1, ..., y_n]``.

    Returns
    -------
    mass : ndarray, shape (n+1,)
        Diagonal of M: ``[I_h, ρAΔx, ..., ρAΔx, ρAΔx/2 + M_p]`` (kg m², then kg).
    stiffness : ndarray, shape (n+1, n+1)
        Symmetric K (N m/rad, N/m and N/rad), the ghost-node rows of ``docs/beam_fd.md`` eqs. (B1)–(B6)
        multiplied by the nodal masses.
    force : ndarray, shape (n+1,)
        F = e_θ: the hub torque enters the hub equation only.
    """
    n = int(sections)
    if n < 4:
        raise ValueError(f"sections must be ≥ 4 (the five-point stencil needs them), got {sections}")
    L, EI, rhoA = props.length, props.flexural_rigidity, props.mass_per_length
    dx = L / n
    # stencil coefficients (times EI/Δx³) on the nodal displacements y_1..y_n, interior rows
    s = sum(c * np.eye(n, k=off) for off, c in ((-2, 1.0), (-1, -4.0), (0, 6.0), (1, -4.0), (2, 1.0)))
    # row y_1 (i = 1): y_{-1} = y_1 − 2Δxθ and y_0 = 0 -> 7y_1 − 4y_2 + y_3 − 2Δxθ     (B2)
    s[0, 0] = 7.0
    # row y_{n-1}: y_{n+1} = 2y_n − y_{n−1} -> y_{n−3} − 4y_{n−2} + 5y_{n−1} − 2y_n     (B4)
    s[n - 2, n - 2], s[n - 2, n - 1] = 5.0, -2.0
    # row y_n, halved (half cell): y_{n−2} − 2y_{n−1} + y_n                              (B5)
    s[n - 1, n - 3 :] = (1.0, -2.0, 1.0)
    K = np.zeros((n + 1, n + 1))
    K[1:, 1:] = s
    # hub row (B1): I_h θ̈ = τ + EI·(2y_1 − 2Δxθ)/Δx²; coupling of row y_1 to θ from (B2)
    K[0, 0] = 2.0 * dx**2
    K[0, 1] = K[1, 0] = -2.0 * dx
    K *= EI / dx**3
    mass = np.full(n + 1, rhoA * dx)
    mass[0] = props.hub_inertia
    mass[n] = rhoA * dx / 2.0 + props.payload_mass
    force = np.zeros(n + 1)
    force[0] = 1.0
    return mass, K, force


def max_omega(props: BeamProperties, sections: int) -> float:
    """Largest natural angular frequency of the semi-discrete model, rad/s (banded eigensolver, O(n))."""
    mass, K, _ = fd_matrices(props, sections)
    n1 = len(mass)
    import scipy.linalg  # imported where used: settings validation imports this module

    d = 1.0 / np.sqrt(mass)
    ks = K * d[:, None] * d[None, :]  # M^{-1/2} K M^{-1/2}, in upper banded storage (bandwidth 2) below
    ab = np.zeros((3, n1))
    for u in range(3):
        ab[2 - u, u:] = np.diagonal(ks, u)
    top = scipy.linalg.eigvals_banded(ab, select="i", select_range=(n1 - 1, n1 - 1))
    return float(np.sqrt(max(top[-1], 0.0)))


def max_stable_time_step(props: BeamProperties, sections: int) -> float:
    """Largest stable Δt, s: the smaller of the λ² ≤ 1/4 bound and the spectral bound Δt·ω_max < 2.

    The central-difference recursion of a mode ω is stable iff ``ω Δt < 2`` (with or without the
    centred modal damping). In the interior ``ω_max² → 16EI/(ρAΔx⁴)``, which is λ² ≤ 1/4; the hub
    row can be stiffer when ``I_h < ρAΔx³/8`` roughly, so both bounds are checked.
    """
    dx = props.length / sections
    lam = math.sqrt(LAMBDA_SQUARED_LIMIT * props.mass_per_length * dx**4 / props.flexural_rigidity)
    w = max_omega(props, sections)
    spectral = 2.0 / w * (1.0 - 1e-9) if w > 0 else math.inf
    return min(lam, spectral)


@dataclass(frozen=True)
class BeamResponse:
    """Outputs of a simulation; sample j is at t = jΔt.

    Attributes
    ----------
    hub_angle : ndarray
        θ, rad.
    tip_displacement : ndarray
        Total tip displacement y(L) = Lθ + w(L), m.
    tip_deflection : ndarray
        Elastic tip deflection w(L) = y(L) − Lθ, m.
    """

    hub_angle: np.ndarray
    tip_displacement: np.ndarray
    tip_deflection: np.ndarray


@dataclass(frozen=True, eq=False)
class FDModel:
    """The discretised hub–beam–payload model at one (Δx, Δt); build it with :func:`build_fd_model`.

    Attributes
    ----------
    props : BeamProperties
    sections : int
        n, FD segments.
    time_step : float
        Δt, s.
    damping_ratio : float
        ζ of every flexible mode.
    lambda_squared : float
        λ² = EIΔt²/(ρAΔx⁴).
    mass, stiffness, force : ndarray
        M (diagonal, as a vector), K and F of :func:`fd_matrices`.
    omega : ndarray, shape (n+1,)
        Natural angular frequencies of the semi-discrete model, rad/s, ascending; ``omega[0] = 0``
        is the rigid-body mode.
    modes : ndarray, shape (n+1, n+1)
        Mass-normalised mode shapes Φ (columns, ``ΦᵀMΦ = I``), DOF ordering ``[θ, y_1..y_n]``.
    """

    props: BeamProperties
    sections: int
    time_step: float
    damping_ratio: float
    lambda_squared: float
    mass: np.ndarray = field(repr=False)
    stiffness: np.ndarray = field(repr=False)
    force: np.ndarray = field(repr=False)
    omega: np.ndarray = field(repr=False)
    modes: np.ndarray = field(repr=False)

    @property
    def dx(self) -> float:
        """Δx = L/n, m."""
        return self.props.length / self.sections

    @property
    def natural_frequencies_hz(self) -> np.ndarray:
        """Flexible-mode frequencies of the semi-discrete model (the generalised eigenproblem), Hz, ascending."""
        return self.omega[1:] / (2.0 * np.pi)

    @property
    def discrete_time_frequencies_hz(self) -> np.ndarray:
        """Frequencies the time-stepped scheme actually oscillates at, Hz.

        Undamped central differences turn ω into ω̃ with ``cos(ω̃Δt) = 1 − ω²Δt²/2``
        (ω̃ ≈ ω(1 + ω²Δt²/24)).
        """
        w = self.omega[1:]
        return np.arccos(np.clip(1.0 - 0.5 * (w * self.time_step) ** 2, -1.0, 1.0)) / (2.0 * np.pi * self.time_step)

    @property
    def output_matrix(self) -> np.ndarray:
        """Rows of :data:`OUTPUTS` on the DOFs ``[θ, y_1..y_n]``: θ, y_n, y_n − Lθ."""
        n1 = self.sections + 1
        c = np.zeros((3, n1))
        c[0, 0] = 1.0
        c[1, -1] = 1.0
        c[2, -1] = 1.0
        c[2, 0] = -self.props.length
        return c

    def _modal_coefficients(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per mode: (c1, c2, g) of η_{j+1} = c1 η_j − c2 η_{j−1} + g τ_j."""
        dt = self.time_step
        a = self.damping_ratio * self.omega * dt  # ζωΔt, 0 for the rigid mode
        b = (self.omega * dt) ** 2
        gamma = self.modes.T @ self.force  # modal participation of the hub torque, 1/sqrt(kg m²)
        return (2.0 - b) / (1.0 + a), (1.0 - a) / (1.0 + a), dt**2 * gamma / (1.0 + a)

    #: modes solved per block before they are combined into outputs (bounds memory at 64·N floats)
    _BLOCK = 64

    def _modal_blocks(self, torque: np.ndarray):
        """Yield ``(k0, eta)`` with ``eta[i]`` = modal coordinate η_{k0+i} at every sample, from rest.

        One banded triangular solve per mode; the yielded buffer is reused, consume it first.
        """
        tau = np.asarray(torque, dtype=float)
        if tau.ndim != 1:
            raise ValueError(f"torque must be one-dimensional, got shape {tau.shape}")
        if not np.isfinite(tau).all():
            raise ValueError("torque contains NaN or inf")
        from scipy.linalg.lapack import dtbtrs

        c1, c2, g = self._modal_coefficients()
        N, modes = len(tau), len(c1)
        buf = np.empty((min(self._BLOCK, modes), N))
        if N == 0:
            for k0 in range(0, modes, len(buf)):
                yield k0, buf[: min(len(buf), modes - k0)]
            return
        # η_j − c1 η_{j−1} + c2 η_{j−2} = g τ_{j−1}, η_0 = η_{−1} = 0: per mode a unit lower-triangular
        # banded (bandwidth 2) Toeplitz system, solved by LAPACK's banded forward substitution
        # (dtbtrs) — the recursion itself, run in compiled code; same role as scipy.signal.lfilter,
        # without the ~0.7 s import of scipy.signal
        ab = np.empty((3, N), order="F")  # LAPACK band storage, Fortran order (no copy in the wrapper)
        ab[0] = 1.0  # unit diagonal (not read with diag="U")
        rhs = np.empty((N, 1), order="F")  # τ_{j−1}; the solution is scaled by g afterwards (linearity)
        rhs[0, 0] = 0.0
        rhs[1:, 0] = tau[:-1]
        for k0 in range(0, modes, len(buf)):
            ks = range(k0, min(k0 + len(buf), modes))
            for i, k in enumerate(ks):
                if k == 0:
                    # rigid mode (c1 = 2, c2 = 1): the same recursion in difference form,
                    # d_{j+1} = d_j + g τ_j, η_{j+1} = η_j + d_{j+1}, as two running sums; the form
                    # 2η_j − η_{j−1} would feed each step's rounding of the large η into the velocity
                    # (a drift ~1e-9 relative over 10⁴ steps)
                    np.cumsum(np.cumsum(rhs[:, 0]), out=buf[i])
                    buf[i] *= g[0]
                    continue
                ab[1] = -c1[k]
                ab[2] = c2[k]
                row = buf[i]
                row[:] = rhs[:, 0]
                x, info = dtbtrs(ab, row[:, None], uplo="L", diag="U", overwrite_b=1)  # solved in place
                if info != 0:  # pragma: no cover - a unit diagonal cannot be singular
                    raise ArithmeticError(f"dtbtrs failed with info={info}")
                if not np.shares_memory(x, row):  # pragma: no cover - f2py copied after all
                    row[:] = x[:, 0]
                row *= g[k]
            yield k0, buf[: len(ks)]

    def simulate(self, torque: np.ndarray) -> BeamResponse:
        """Response from rest to a hub torque sequence.

        Parameters
        ----------
        torque : ndarray, shape (N,)
            τ_j, N m, applied over step j (it enters Y_{j+1}).

        Returns
        -------
        BeamResponse
            Sample j at t = jΔt (sample 0 is the rest state). Memory O(N), whatever the number of modes.
        """
        coef = self.output_matrix @ self.modes  # (3, n+1): outputs per unit modal coordinate
        out = np.zeros((3, len(np.asarray(torque))))
        for k0, eta in self._modal_blocks(torque):
            out += coef[:, k0 : k0 + len(eta)] @ eta
        return BeamResponse(hub_angle=out[0], tip_displacement=out[1], tip_deflection=out[2])

    def simulate_dofs(self, torque: np.ndarray) -> np.ndarray:
        """All generalised coordinates q_j = [θ, y_1..y_n] from rest, shape (N, n+1) (rad, m)."""
        q = np.zeros((len(np.asarray(torque)), self.sections + 1))
        for k0, eta in self._modal_blocks(torque):
            q += eta.T @ self.modes[:, k0 : k0 + len(eta)].T
        return q

    def state_space(self, coordinates: str = "physical") -> DiscreteStateSpace:
        """The same scheme as a discrete LTI system at Δt (state ordering in :class:`DiscreteStateSpace`).

        Parameters
        ----------
        coordinates : {"physical", "modal"}
            ``"physical"``: ``x = [q_j, q_j − q_{j−1}]`` (below). ``"modal"``: ``x = [η_j, η_j − η_{j−1}]``
            with ``q = Φη`` (mode 0 rigid, then the flexible modes ascending): A is block diagonal and
            stepping it reproduces :meth:`simulate` to ~1e-12 (no rounding feeds the rigid double
            integrator), the better choice for long closed-loop runs and matrix powers.

        With ``d_j = q_j − q_{j−1}``, ``P = Δt²M⁻¹K`` and ``R = (M + ΔtC/2)⁻¹M = I − S``, the centred scheme
        ``(M + ΔtC/2) q_{j+1} = (2M − Δt²K) q_j − (M − ΔtC/2) q_{j−1} + Δt²F τ_j`` is::

            d_{j+1} = −R P q_j + (I − 2S) d_j + b τ_j,   q_{j+1} = q_j + d_{j+1},   b = Δt² R M⁻¹F

        so ``A = [[I − RP, I − 2S], [−RP, I − 2S]]``, ``B = [b; b]``, where
        ``S = Φ_f diag(ζωΔt/(1 + ζωΔt)) Φ_fᵀM`` over the flexible modes (``S = 0`` undamped; the rigid
        mode is undamped). P is formed from K itself, whose rigid null vector is exact to rounding, and
        the difference state keeps the double root z = 1 of the rigid rotation well conditioned: stepping
        ``x`` reproduces :meth:`simulate` to ~1e-9 relative over 10⁵ steps, where the textbook state
        ``[q_j, q_{j−1}]`` or a modal P drifts by ~1e-8–1e-7 (rounding feeding a double integrator).
        """
        if coordinates == "modal":
            return self._modal_state_space()
        if coordinates != "physical":
            raise ValueError(f"coordinates must be 'physical' or 'modal', got {coordinates!r}")
        n1 = self.sections + 1
        dt = self.time_step
        eye = np.eye(n1)
        P = dt**2 * self.stiffness / self.mass[:, None]
        b = dt**2 * self.force / self.mass
        if self.damping_ratio > 0:
            a = self.damping_ratio * self.omega[1:] * dt
            phi = self.modes[:, 1:]
            S = (phi * (a / (1.0 + a))) @ (phi.T * self.mass[None, :])
            P = P - S @ P
            b = b - S @ b
            I2S = eye - 2.0 * S
        else:
            I2S = eye
        A = np.zeros((2 * n1, 2 * n1))
        A[:n1, :n1] = eye - P
        A[:n1, n1:] = I2S
        A[n1:, :n1] = -P
        A[n1:, n1:] = I2S
        B = np.concatenate((b, b))
        C = np.zeros((3, 2 * n1))
        C[:, :n1] = self.output_matrix
        return DiscreteStateSpace(A=A, B=B, C=C, dt=dt)

    def _modal_state_space(self) -> DiscreteStateSpace:
        # e_{j+1} = η_{j+1} − η_j = −β η_j + c2 e_j + g τ_j,  η_{j+1} = (1 − β) η_j + c2 e_j + g τ_j,
        # β = ω²Δt²/(1 + ζωΔt) = 1 + c2 − c1 (exactly 0 for the rigid mode, where c2 = 1)
        n1 = self.sections + 1
        dt = self.time_step
        a = self.damping_ratio * self.omega * dt
        beta = (self.omega * dt) ** 2 / (1.0 + a)
        _, c2, g = self._modal_coefficients()
        A = np.zeros((2 * n1, 2 * n1))
        i = np.arange(n1)
        A[i, i] = 1.0 - beta
        A[i, n1 + i] = c2
        A[n1 + i, i] = -beta
        A[n1 + i, n1 + i] = c2
        B = np.concatenate((g, g))
        C = np.zeros((3, 2 * n1))
        C[:, :n1] = self.output_matrix @ self.modes
        return DiscreteStateSpace(A=A, B=B, C=C, dt=dt)


def _time_step_error(props: BeamProperties, sections: int, time_step: float, why: str) -> UnstableTimeStepError:
    best = max_stable_time_step(props, sections)
    return UnstableTimeStepError(
        f"simulate.time_step {time_step:g} s is unstable for the explicit FD scheme: {why}; "
        f"the largest stable simulate.time_step for {sections} sections is {best:.6g} s"
    )


def build_fd_model(props: BeamProperties, sections: int, time_step: float, damping_ratio: float = 0.0) -> FDModel:
    """Discretise the beam and solve its generalised eigenproblem ``K φ = ω² M φ``.

    Parameters
    ----------
    props : BeamProperties
        The beam.
    sections : int
        n, FD segments (≥ 4).
    time_step : float
        Δt, s.
    damping_ratio : float, optional
        ζ of every flexible mode (0 ≤ ζ < 1); the rigid mode is undamped.

    Returns
    -------
    FDModel

    Raises
    ------
    UnstableTimeStepError
        If λ² > 1/4 or Δt·ω_max ≥ 2 (the message gives the largest stable step).
    """
    mass, K, force = fd_matrices(props, sections)
    lam2 = lambda_squared(props, sections, time_step)
    if lam2 > LAMBDA_SQUARED_LIMIT:
        raise _time_step_error(props, sections, time_step, f"λ² = {lam2:.4g} > {LAMBDA_SQUARED_LIMIT}")
    d = 1.0 / np.sqrt(mass)
    import scipy.linalg

    w2, v = scipy.linalg.eigh(K * d[:, None] * d[None, :])
    # mode 0 is the rigid rotation q = [1, x_1, ..., x_n]·θ (K q = 0 exactly); replace the
    # numerically computed near-zero pair by the exact one so the rigid mode neither drifts nor oscillates
    n = int(sections)
    rigid = np.concatenate(([1.0], np.arange(1, n + 1) * (props.length / n)))  # rad, m per rad of rotation
    u0 = rigid / d  # the rigid mode in the scaled coordinates M^{1/2} q
    u0 /= np.linalg.norm(u0)
    v[:, 0] = u0
    v[:, 1:] -= np.outer(u0, u0 @ v[:, 1:])  # flexible modes exactly orthogonal to it (a ~1e-13 correction)
    v[:, 1:] /= np.linalg.norm(v[:, 1:], axis=0)
    modes = v * d[:, None]
    w2[0] = 0.0
    if np.any(w2[1:] <= 0):
        raise ArithmeticError("the FD stiffness has a second zero mode; the discretisation is singular")
    omega = np.sqrt(w2)
    if omega[-1] * time_step >= 2.0:
        raise _time_step_error(
            props, sections, time_step,
            f"Δt·ω_max = {omega[-1] * time_step:.4g} ≥ 2 (the hub or tip boundary rows are stiffer than the "
            f"interior, so λ² = {lam2:.4g} ≤ {LAMBDA_SQUARED_LIMIT} is not sufficient here)",
        )
    return FDModel(
        props=props, sections=n, time_step=float(time_step), damping_ratio=float(damping_ratio),
        lambda_squared=lam2, mass=mass, stiffness=K, force=force, omega=omega, modes=modes,
    )

