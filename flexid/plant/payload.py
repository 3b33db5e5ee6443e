"""The FD beam whose tip payload changes while it runs (picked up, or set down), at a controller rate.

Pure numerical core: numpy only, no file I/O, no config objects, SI units. It composes
:mod:`flexid.plant.beam` (one :class:`~flexid.plant.beam.FDModel` per payload value) and adds only
the change of payload between two of them, derived in ``docs/beam_fd.md`` §8:

* displacements are continuous: ``q⁺ = q⁻`` (the mass is picked up where the tip is);
* the diagonal lumped mass matrix changes in its tip entry only, ``m_n → m_n + ΔM``;
* **pickup** (ΔM > 0, the payload at rest before): a perfectly plastic impact at the tip node. The
  impulse acts on the tip node only, so every other velocity is continuous and the tip's follows
  from the momentum of the tip node and payload, ``(m_n + ΔM) d_n⁺ = m_n d_n⁻`` (eq. P2), i.e.
  ``M⁺ d⁺ = M⁻ d⁻`` row by row. The angular momentum about the hub, ``H = rᵀ M d / Δt`` with the
  rigid vector ``r = [1, x_1, …, x_n]`` (eq. P1), is then the same before and after, exactly;
* **set-down** (ΔM < 0): the payload leaves with the tip's velocity, every velocity is continuous;
  the beam's H drops by what the released payload carries away (the total is conserved).

Here ``d_j = q_j − q_{j−1}`` is the difference state of :meth:`FDModel.state_space`: the central
scheme conserves ``rᵀ M d_j`` exactly when τ = 0 (``rᵀK = 0``, ``rᵀC = 0``; ``docs/beam_fd.md`` §8), so
this discrete H is the invariant the change must keep.

The beam is advanced at the controller rate ``Ts = k Δt`` with the torque held over each sample
(zero-order hold), in the modal coordinates of each :class:`FDModel`, where the ``k`` FD steps are
one 2×2 matrix power per mode (:func:`lifted_modal`). A payload change happens at a controller
sample (its time is rounded to the nearest one, :meth:`PayloadBeam.change_samples`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from flexid.plant.beam import BeamProperties, FDModel, build_fd_model


@dataclass(frozen=True)
class PayloadChange:
    """The tip payload becomes ``mass`` (kg, ≥ 0, the total from then on) at ``time`` (s, ≥ 0)."""

    time: float
    mass: float


@dataclass(frozen=True, eq=False)
class LiftedBeam:
    """One FD beam at the controller rate, modal coordinates ``x = [η, e]`` (``q = Φη``, ``d = Φe``).

    Attributes
    ----------
    model : FDModel
        The beam at Δt.
    Ad : ndarray (2(n+1), 2(n+1))
        ``A^k`` of the modal state space (block diagonal, one 2×2 block per mode).
    Bd : ndarray (2(n+1),)
        ``Σ_{i<k} A^i B``, per N m held over the sample.
    C : ndarray (3, 2(n+1))
        Hub angle (rad), tip displacement (m), tip deflection (m) at the sample.
    """

    model: FDModel
    Ad: np.ndarray = field(repr=False)
    Bd: np.ndarray = field(repr=False)
    C: np.ndarray = field(repr=False)

    @property
    def first_mode_hz(self) -> float:
        """Lowest flexible mode of the semi-discrete model, Hz."""
        return float(self.model.natural_frequencies_hz[0])

    def physical(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(q, d)``: DOFs ``[θ, y_1..y_n]`` (rad, m) and their last difference ``q_j − q_{j−1}``."""
        n1 = self.model.sections + 1
        return self.model.modes @ x[:n1], self.model.modes @ x[n1:]

    def modal(self, q: np.ndarray, d: np.ndarray) -> np.ndarray:
        """The modal state of physical ``(q, d)``: ``η = ΦᵀM q``, ``e = ΦᵀM d`` (``ΦᵀMΦ = I``)."""
        phi_m = self.model.modes.T * self.model.mass[None, :]
        return np.concatenate([phi_m @ q, phi_m @ d])


def lifted_modal(model: FDModel, hold: int) -> LiftedBeam:
    """The modal state space of ``model`` with the torque held over ``hold`` ≥ 1 FD steps.

    Each mode's block ``[[1 − β, c2], [−β, c2]]`` (:meth:`FDModel.state_space`, ``"modal"``) is raised
    to the power ``k`` by ``k`` products of 2×2 matrices, all modes at once; the rigid block
    ``[[1, 1], [0, 1]]`` is exact in floating point.
    """
    k = int(hold)
    ss = model.state_space("modal")
    n1 = model.sections + 1
    i = np.arange(n1)
    blocks = np.empty((n1, 2, 2))
    blocks[:, 0, 0], blocks[:, 0, 1] = ss.A[i, i], ss.A[i, n1 + i]
    blocks[:, 1, 0], blocks[:, 1, 1] = ss.A[n1 + i, i], ss.A[n1 + i, n1 + i]
    b = np.stack([ss.B[:n1], ss.B[n1:]], axis=1)  # (n1, 2)
    power = np.broadcast_to(np.eye(2), (n1, 2, 2)).copy()
    total = np.zeros((n1, 2))
    for _ in range(k):
        total += np.einsum("mij,mj->mi", power, b)
        power = np.einsum("mij,mjk->mik", blocks, power)
    Ad = np.zeros((2 * n1, 2 * n1))
    Ad[i, i], Ad[i, n1 + i] = power[:, 0, 0], power[:, 0, 1]
    Ad[n1 + i, i], Ad[n1 + i, n1 + i] = power[:, 1, 0], power[:, 1, 1]
    Bd = np.concatenate([total[:, 0], total[:, 1]])
    return LiftedBeam(model=model, Ad=Ad, Bd=Bd, C=ss.C)


def change_state(before: LiftedBeam, after: LiftedBeam, x: np.ndarray) -> np.ndarray:
    """The modal state of ``after`` just past a payload change from ``before``'s state ``x`` (eqs. P1–P3).

    ``q`` is continuous; ``d`` keeps every entry but the tip's, which is
    ``m_n⁻ d_n⁻ / m_n⁺`` on a pickup (``m_n⁺ > m_n⁻``) and continuous on a set-down.
    """
    q, d = before.physical(np.asarray(x, dtype=float))
    m_old, m_new = before.model.mass[-1], after.model.mass[-1]
    if m_new > m_old:
        d[-1] = d[-1] * (m_old / m_new)
    return after.modal(q, d)


@dataclass(frozen=True, eq=False)
class PayloadBeam:
    """The FD beam with a schedule of payload changes, at the controller rate ``Ts = hold·Δt``.

    Parameters
    ----------
    props : BeamProperties
        The beam; its ``payload_mass`` is the payload before the first change.
    sections, time_step, damping_ratio
        As :func:`flexid.plant.beam.build_fd_model`.
    hold : int
        k: FD steps per controller sample.
    changes : sequence of PayloadChange
        In time order; each at the controller sample nearest its time.
    """

    props: BeamProperties
    sections: int
    time_step: float
    damping_ratio: float
    hold: int
    changes: tuple[PayloadChange, ...] = ()
    beams: tuple[LiftedBeam, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        times = [c.time for c in self.changes]
        if times != sorted(times):
            raise ValueError(f"payload changes must be in time order, got times {times}")
        object.__setattr__(self, "changes", tuple(self.changes))
        masses = [self.props.payload_mass] + [c.mass for c in self.changes]
        cache: dict[float, LiftedBeam] = {}
        for m in masses:
            if m not in cache:
                model = build_fd_model(dataclasses.replace(self.props, payload_mass=float(m)), self.sections,
                                       self.time_step, self.damping_ratio)
                cache[m] = lifted_modal(model, self.hold)
        object.__setattr__(self, "beams", tuple(cache[m] for m in masses))

    @property
    def sample_time(self) -> float:
        """Ts = k Δt, s."""
        return self.hold * self.time_step

    def change_samples(self) -> list[int]:
        """Controller sample of each change, ``round(time / Ts)``."""
        return [int(round(c.time / self.sample_time)) for c in self.changes]

    def payload_at(self, samples: int) -> np.ndarray:
        """Tip payload over samples ``0..samples−1`` (kg): the mass active while each sample's torque is applied."""
        m = np.full(samples, self.props.payload_mass, dtype=float)
        for s, c in zip(self.change_samples(), self.changes):
            m[min(s, samples):] = c.mass
        return m

    def simulate(self, torque: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Open-loop response from rest to a torque held over each controller sample.

        Parameters
        ----------
        torque : ndarray (K,)
            τ_j, N m, held over sample j (FD steps ``jk … jk + k − 1``).

        Returns
        -------
        outputs : ndarray (K + 1, 3)
            Hub angle (rad), tip displacement (m), tip deflection (m) at samples ``0..K``.
        states : ndarray (K + 1, 2(n+1))
            The modal state at each sample, in the coordinates of the beam active *after* that
            sample's change (if any).
        """
        tau = np.asarray(torque, dtype=float)
        K = tau.size
        starts = dict(zip(self.change_samples(), range(1, len(self.changes) + 1)))
        seg = 0
        beam = self.beams[0]
        x = np.zeros(beam.Ad.shape[0])
        out = np.empty((K + 1, 3))
        states = np.empty((K + 1, x.size))
        for j in range(K + 1):
            out[j] = beam.C @ x
            while j in starts and seg < starts[j]:  # several changes may round to one sample
                seg += 1
                x = change_state(beam, self.beams[seg], x)
                beam = self.beams[seg]
            states[j] = x
            if j < K:
                x = beam.Ad @ x + beam.Bd * tau[j]
        return out, states


def schedule(props: BeamProperties, sections: int, time_step: float, damping_ratio: float, hold: int,
             changes: Sequence[PayloadChange]) -> PayloadBeam:
    """A :class:`PayloadBeam` (the changes sorted by time)."""
    return PayloadBeam(props, int(sections), float(time_step), float(damping_ratio), int(hold),
                       tuple(sorted(changes, key=lambda c: c.time)))
