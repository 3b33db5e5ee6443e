"""The exact, batched step-cost evaluator of the optimisers (:class:`StepCost`): the costs of
:data:`flexid.control.cost.COSTS` on the closed-loop step error of an ARX model, for a whole
population at once. ``docs/tuning.md`` derives it.
"""

from __future__ import annotations

import numpy as np

from flexid.control.cost import COSTS, ErrorSums
from flexid.control.loops import (
    loop_templates,
    plant_delta,
    regressor_loop,
)
from flexid.control.lti import power_minus_identity, stable_by_powers


def _sum_sq_step(E: np.ndarray, h: np.ndarray, K: int, x0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``Σ_{k<K} (h F^k X0)²`` for ``F = I + E`` (P, M, M) and ``X0 = x0`` (M,) (default ``e_{M−1}``, the reference state).

    ``W_s = Σ_{j<s} (Fʲ)ᵀ hᵀh Fʲ`` doubles as ``W_{2s} = W_s + (Fˢ)ᵀ W_s Fˢ`` and the horizon
    is split into its binary digits ``K = s_1 + s_2 + …`` (least significant first): with
    ``x_r = F^r X0`` the state after the digits done so far, the next block adds
    ``x_rᵀ W_s x_r`` and moves the state to ``x_{r+s} = Fˢ x_r``. Powers are carried as
    ``Fˢ − I`` (``E_{2s} = 2E_s + E_s²``) so the δ-dynamics are not rounded against the identity.

    Returns
    -------
    total : ndarray, shape (P,)
        The sum of squares (exact for the finite horizon, up to rounding).
    Es : ndarray, shape (P, M, M)
        ``F^s − I`` for the largest ``s = 2^j ≤ K``, reused by the stability test.
    """
    P, M, _ = E.shape
    m = int(K)
    # Z[0] = W_s, Z[1] = E_s, updated in place: one batched product gives W_s E_s and E_s E_s
    Z = np.empty((2, P, M, M))
    Z[0] = np.outer(h, h)  # W_1
    Z[1] = E
    Ws, Es = Z[0], Z[1]
    eye = np.eye(M)
    x = np.zeros((P, M, 1))
    if x0 is None:
        x[:, M - 1, 0] = 1.0
    else:
        x[:, :, 0] = x0
    total = np.zeros(P)
    while True:
        if m & 1:
            total += (x * np.matmul(Ws, x)).sum(axis=(1, 2))
            x = x + np.matmul(Es, x)
        m >>= 1
        if not m:
            break
        Fs = Es + eye  # F^s
        Y = np.matmul(Z, Fs)  # [W_s F^s, E_s F^s]
        np.add(Ws, np.matmul(Fs.transpose(0, 2, 1), Y[0]), out=Ws)  # W_2s = W_s + (F^s)ᵀ W_s F^s
        np.add(Es, Y[1], out=Es)  # E_2s = E_s + E_s F^s = 2 E_s + E_s²
    return total, Es.copy()


def _abs_error_sums(E: np.ndarray, h: np.ndarray, K: int, block: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """``Σ_{k<K} |e_k|`` and ``Σ_{k<K} k |e_k|`` of ``e_k = h F^k e_last`` (F = I + E, P loops at once).

    No closed form exists for absolute values, so every sample is computed, in blocks: the rows
    ``h Fⁱ`` (i < block) are built once per loop, each block of errors is one batched product
    with the block's initial state, and the state jumps a block ahead with ``F^block − I``.
    """
    P, M, _ = E.shape
    L = max(1, min(int(block), int(K)))
    H = np.empty((P, L, M))
    row = np.broadcast_to(h, (P, M)).copy()
    for i in range(L):
        H[:, i] = row
        row = row + np.matmul(row[:, None, :], E)[:, 0]
    EL = power_minus_identity(E, L)
    x = np.zeros((P, M, 1))
    x[:, M - 1, 0] = 1.0
    s0 = np.zeros(P)
    s1 = np.zeros(P)
    for j0 in range(0, int(K), L):
        n = min(L, int(K) - j0)
        a = np.abs(np.matmul(H[:, :n], x)[..., 0])
        s0 += a.sum(axis=1)
        s1 += a @ (j0 + np.arange(n, dtype=float))
        x = x + np.matmul(EL, x)
    return s0, s1


def _lifted_error_sums(
    A: np.ndarray, Br: np.ndarray, cy: np.ndarray, K: int, block: int = 16, dtype=np.float64, chunk: int = 4096
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``Σ e_k²``, ``Σ |e_k|`` and ``Σ k |e_k|`` over ``k < K`` of the unit-step error ``e_k = 1 − cy x_k``,
    ``x⁺ = A x + Br``, ``x_0 = 0``, simulated for the population at once.

    Block lifting: the ``block`` outputs after a block-start state ``x_b`` are ``1 − O x_b − g``
    (``O`` stacks ``cy A^m``, ``g`` the step response inside a block), and ``x_{b+1} = A^M x_b + s_M``,
    both from one product per block. Every sample is computed, as a per-sample recursion would;
    only the ``K/M`` block starts are a Python loop, and the sums are taken every ``chunk`` samples.
    """
    A, Br, cy = (np.asarray(v, dtype=dtype) for v in (A, Br, cy))
    P, n, _ = A.shape
    K = int(K)
    M = max(1, min(int(block), K))
    # [O; A^M] x_b + [g; s_M]: the block's outputs and the next block-start state
    lift = np.empty((P, M + n, n), dtype=dtype)
    offset = np.empty((P, M + n, 1), dtype=dtype)
    power = np.broadcast_to(np.eye(n, dtype=dtype), (P, n, n)).copy()
    s = np.zeros((P, n), dtype=dtype)
    for m in range(M):
        lift[:, m] = cy @ power
        offset[:, m, 0] = s @ cy
        power = A @ power
        s = np.einsum("pij,pj->pi", A, s) + Br
    lift[:, M:] = power
    offset[:, M:, 0] = s
    per_chunk = max(1, int(chunk) // M)
    y = np.empty((P, per_chunk * M), dtype=dtype)
    x = np.zeros((P, n, 1), dtype=dtype)
    sq, ab, kab = (np.zeros(P, dtype=dtype) for _ in range(3))
    k0 = 0
    with np.errstate(over="ignore", invalid="ignore"):
        while k0 < K:
            nblk = min(per_chunk, -(-(K - k0) // M))
            for j in range(nblk):
                z = np.matmul(lift, x)
                z += offset
                y[:, j * M : (j + 1) * M] = z[:, :M, 0]
                x = z[:, M:]
            L = min(nblk * M, K - k0)
            e = 1.0 - y[:, :L]
            sq += np.einsum("pk,pk->p", e, e)
            ae = np.abs(e)
            ab += ae.sum(axis=1)
            kab += ae @ np.arange(k0, k0 + L, dtype=dtype)
            k0 += L
    return sq.astype(np.float64), ab.astype(np.float64), kab.astype(np.float64)


class StepCost:
    """Exact, batched cost of the closed-loop step error on one plant (the optimisers' objective on the paper path).

    Parameters
    ----------
    a, b : array_like
        ARX coefficients (``nk`` samples of delay, ``nk = 1`` in the paper).
    N, Ts : float
        Derivative filter coefficient (1/s) and sample time (s).
    samples : int
        Horizon ``K``; the error is taken at ``k = 0 … K−1`` (``e_0 = r``: the plant has a delay).
    reference : float
        Step height ``R`` (the model's output units).
    cost : {"mse", "ise", "iae", "itae"}
        ``mse = (1/K) Σ e_k²`` (eq. 25), ``ise = Ts Σ e_k²``, ``iae = Ts Σ |e_k|``,
        ``itae = Ts Σ k Ts |e_k|``.
    nk : int
        Plant input delay, samples.

    Notes
    -----
    Calling the object with gains (P, 3) returns the P costs; ``+inf`` for a loop with a pole
    on or outside the unit circle (the cancelled integrator of Ki = 0 excluded) or a
    non-finite result, never NaN. ``mse``/``ise`` use :func:`_sum_sq_step` (exact finite
    horizon, ``O(log K)``, batched); ``iae``/``itae`` compute every sample, batched and in
    blocks (:func:`_abs_error_sums`, ``O(K)``).
    ``evaluations`` counts the candidates evaluated so far.

    *Self-check.* The doubling is exact in exact arithmetic, but in floating point its accuracy
    depends on how the δ-realisation is scaled: for low orders (the paper's order 4 at 20 µs)
    it matches a long-double loop to ~1e-14, while for a high order at a coarse sample time
    (order 16 at 4 ms) the δ-coefficients grow like ``Ts^−order`` and its error reaches 1e-3.
    So on the first population a few stable candidates are also simulated sample by sample in
    long double (:func:`_lifted_error_sums`, regressor coordinates, the reference); if the doubling
    is further than ``CHECK_TOLERANCE`` from it, every later cost is computed by that
    simulation in double precision instead (accurate where the doubling is not: coarse sample
    times). ``method`` and ``check_error`` (the chosen method's worst relative difference from
    that reference on the checked candidates: an upper bound at the reference's own accuracy,
    ~1e-12 on the paper's loop, docs/tuning.md) record the outcome; the decision is a deterministic function of the
    plant and the first population.
    """

    #: relative error against the long-double simulation above which the doubling is abandoned
    CHECK_TOLERANCE = 1e-9
    #: candidate samples per lifted block of the double-precision simulation, largest first; the
    #: largest within a tenth of CHECK_TOLERANCE on the checked candidates is used (docs/tuning.md)
    SIMULATION_BLOCKS = (8, 4, 2, 1)
    #: the long-double reference needs fewer steps (its rounding is 2 000x smaller)
    REFERENCE_BLOCK = 16

    def __init__(self, a, b, N: float, Ts: float, samples: int, reference: float = 1.0, cost: str = "mse", nk: int = 1):
        if cost not in COSTS:
            raise ValueError(f"unknown cost {cost!r}; allowed: {', '.join(COSTS)}")
        if COSTS[cost].from_sums is None:
            raise ValueError(f"cost {cost!r} has no exact-sum form; StepCost evaluates only costs with one")
        if int(samples) < 1:
            raise ValueError(f"samples must be ≥ 1, got {samples}")
        self.a, self.b, self.nk = np.asarray(a, dtype=float), np.asarray(b, dtype=float), nk
        self.N, self.Ts, self.K, self.R, self.cost = float(N), float(Ts), int(samples), float(reference), cost
        self.plant = plant_delta(a, b, Ts, nk)
        n = self.plant.order
        self._M = n + 3
        self._h = np.zeros(self._M)
        self._h[:n] = -self.plant.C
        self._h[self._M - 1] = 1.0  # e = r − C x_p
        # Ts·A_aug = T0 + (Kp + Kd N)·T1 + Kd N·T2 + Ki·T3: one small matrix product per population
        T = Ts * loop_templates(self.plant, self.N)
        self._templates = T.reshape(4, -1)
        # the same loop about its gain-independent unit-step equilibrium X∞, without the reference
        # state (M = n + 2); a plant with a zero at z = 1 has none (docs/tuning.md, "equilibrium form")
        self._z_form = bool(self.plant.C[n - 1] != 0.0 and np.isfinite(1.0 / self.plant.C[n - 1]))
        if self._z_form:
            Mz = n + 2
            xinf = np.zeros(Mz)
            xinf[n - 1] = 1.0 / self.plant.C[n - 1]
            xinf[n] = -self.plant.A[0, n - 1] * xinf[n - 1] / self.plant.B[0]
            self._z0 = -xinf
            self._hz = np.zeros(Mz)
            self._hz[:n] = -self.plant.C
            self._templates_z = np.ascontiguousarray(T[:, :Mz, :Mz]).reshape(4, -1)
        self.evaluations = 0
        self.method: str | None = None  # fast_method or "simulation", fixed by the first call
        self.check_error = float("nan")
        self.simulation_block = 1

    def simulated(self, gains: np.ndarray, dtype=np.float64, block: int | None = None) -> np.ndarray:
        """The cost of the given gains by simulating every sample (regressor coordinates); inf if not finite.

        Stability is not tested here: pass stable gains (``__call__`` does).
        """
        G = np.atleast_2d(np.asarray(gains, dtype=float))
        A, Br, cy = regressor_loop(self.a, self.b, self.nk, self.N, self.Ts, G)
        sums = _lifted_error_sums(A, Br, cy, self.K, block=block or self.simulation_block, dtype=dtype)
        val = COSTS[self.cost].from_sums(ErrorSums(*sums), self.K, self.Ts, self.R)
        return np.where(np.isfinite(val), val, np.inf)

    def __call__(self, gains: np.ndarray) -> np.ndarray:
        G = np.atleast_2d(np.asarray(gains, dtype=float))
        P = G.shape[0]
        self.evaluations += P
        n, M, K, Ts, R = self.plant.order, self._M, self.K, self.Ts, self.R
        ki = G[:, 1]
        kdn = G[:, 2] * self.N
        coef = np.column_stack([np.ones(P), G[:, 0] + kdn, kdn, ki])
        z = self._z_form
        Ez = (coef @ (self._templates_z if z else self._templates)).reshape(P, M - 1 if z else M, -1)
        out = np.full(P, np.inf)
        ok = np.isfinite(Ez).all(axis=(1, 2))
        if not ok.any():
            return out
        idx = np.flatnonzero(ok)
        if idx.size < P:
            Ez = Ez[idx]
        with np.errstate(over="ignore", invalid="ignore"):
            total, Es = _sum_sq_step(Ez, self._hz, K, self._z0) if z else _sum_sq_step(Ez, self._h, K)
            stable = stable_by_powers(Es, ki[idx] == 0, n, states=M - 1)  # the loop's states, not the reference
            idx, total = idx[stable], total[stable]
            if self.fast_method == "doubling":
                sums = ErrorSums(square=total, absolute=None, time_absolute=None)
            else:
                E = (coef[idx] @ self._templates).reshape(idx.size, M, M)
                sums = ErrorSums(total, *_abs_error_sums(E, self._h, K))
            val = COSTS[self.cost].from_sums(sums, K, Ts, R)
        out[idx] = np.where(np.isfinite(val) & (val >= 0), val, np.inf)
        if self.method != self.fast_method:
            out = self._checked(G, out)
        return self._rescued(G, out)

    #: a loop the δ-form calls unstable is simulated instead when the eigenvalues of its
    #: regressor-coordinates matrix put every pole this far inside the unit circle (docs/tuning.md)
    RESCUE_MARGIN = 1e-6

    def _rescued(self, G: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Second opinion on the loops the δ-form judged unstable (or could not evaluate).

        At a high order and a coarse sample time the δ-realisation's coefficients grow like
        ``Ts^−order`` and its powers overflow or lose every digit, so stable loops are judged
        unstable (order 16 and 18 of the recommended model at 4 ms: every loop). The regressor
        coordinates are O(1) in every entry: where their closed loop's spectral radius is below
        ``1 − RESCUE_MARGIN`` the cost is the per-sample simulation of :meth:`simulated`. Only
        while the δ-form has not passed its accuracy check (``method`` is not the fast method:
        undecided, or ``simulation``): where it passed (the paper path, 20 µs, where the
        regressor coordinates are the inaccurate ones near z = 1) its verdicts stand, and the
        numbers are those of 0.2 (the regression pin).
        """
        bad = np.flatnonzero(~np.isfinite(out))
        if not bad.size or self.method == self.fast_method:
            return out  # the δ-form passed its accuracy check: its verdicts stand
        A, _, _ = regressor_loop(self.a, self.b, self.nk, self.N, self.Ts, G[bad])
        n = A.shape[1] - 2
        idle = G[bad, 1] == 0.0  # the idle integrator's pole z = 1 is cancelled (unreachable from rest)
        A[idle, n, :] = 0.0
        A[idle, :, n] = 0.0
        with np.errstate(over="ignore", invalid="ignore"):
            ok = np.isfinite(A).all(axis=(1, 2))
            rho = np.full(bad.size, np.inf)
            if ok.any():
                rho[ok] = np.max(np.abs(np.linalg.eigvals(A[ok])), axis=1)
        keep = bad[rho < 1.0 - self.RESCUE_MARGIN]
        if keep.size:
            out = out.copy()
            out[keep] = self.simulated(G[keep])
        return out

    @property
    def fast_method(self) -> str:
        """Name of the fast path: the O(log K) doubling (mse, ise) or the δ-form block simulation (iae, itae)."""
        return "doubling" if COSTS[self.cost].squared_only else "delta simulation"

    def _checked(self, G: np.ndarray, fast: np.ndarray, probes: int = 4) -> np.ndarray:
        stable = np.flatnonzero(np.isfinite(fast))
        if self.method is None:
            if not stable.size:
                return fast  # nothing to compare yet: decide on the next population
            pick = stable[:probes]
            ref = self.simulated(G[pick], dtype=np.longdouble, block=self.REFERENCE_BLOCK)
            err_fast = float(np.max(np.abs(fast[pick] - ref) / np.abs(ref)))
            if err_fast <= self.CHECK_TOLERANCE:
                self.method, self.check_error = self.fast_method, err_fast
                return fast
            self.method = "simulation"
            for block in self.SIMULATION_BLOCKS:
                self.simulation_block = block
                self.check_error = float(np.max(np.abs(self.simulated(G[pick]) - ref) / np.abs(ref)))
                if self.check_error <= self.CHECK_TOLERANCE / 10:
                    break
        slow = np.full_like(fast, np.inf)
        slow[stable] = self.simulated(G[stable])
        return slow


def step_cost(
    a, b, gains: np.ndarray, N: float, Ts: float, samples: int, reference: float = 1.0,
    cost: str = "mse", nk: int = 1,
) -> np.ndarray:
    """Cost of the closed-loop step error for a population of gains ``[Kp, Ki, Kd]`` (P, 3); see :class:`StepCost`."""
    return StepCost(a, b, N, Ts, samples, reference, cost, nk)(gains)
