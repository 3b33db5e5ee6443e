"""The reference process of ``bench_overhead.py``: Python importing numpy and stepping the paper's
FD scheme (20 sections, 137 686 steps of 20 µs) with a plain per-sample numpy loop.

Self-contained on purpose (no flexid import): it is the yardstick "one plain simulation in a
fresh interpreter" that a stage's wall time is divided by. The scheme is the explicit central
difference q_{j+1} = 2q_j − q_{j−1} − P q_j + b τ_j (P = λ² S, b the hub-torque column) on the
pinned-free beam (docs/contract.md §4), written as the per-step loop of ``bench_simulate.py`` (hub and
tip recorded every step); boundary rows are the usual ghost-node closure, accurate enough for a
timing yardstick (the stage's own FD core is tested against analytic references elsewhere).
"""

import numpy as np

N, STEPS, DT = 20, 137_686, 2.0e-5
L, E, W, TH, RHO, IH = 0.9, 71e9, 0.019008, 0.0032004, 2710.0, 5.8598e-4
EI, RA = E * W * TH**3 / 12, RHO * W * TH
dx = L / N
lam2 = EI * DT**2 / (RA * dx**4)
S = np.zeros((N, N))
for i in range(N):
    for j, c in zip(range(i - 2, i + 3), (1.0, -4.0, 6.0, -4.0, 1.0)):
        if 0 <= j < N:
            S[i, j] += c
S[-1, -1], S[-1, -2], S[-2, -1] = 1.0, -2.0, -2.0  # free end: y'' = y''' = 0 (ghost nodes)
S[-2, -2] = 5.0
P = lam2 * S
b = np.zeros(N)
b[0] = DT**2 / IH * dx
tau = np.zeros(STEPS)
k0, k1 = int(0.1 / DT), int(0.375 / DT)
tau[k0:k1], tau[k1 : k1 + (k1 - k0)] = 0.3, -0.3
q, qp = np.zeros(N), np.zeros(N)
out = np.empty((STEPS, 2))
for j, t in enumerate(tau):
    out[j] = q[0], q[-1]
    q, qp = 2.0 * q - qp - P @ q + b * t, q
print(f"{np.max(np.abs(out[:, 1])):.6g}")
