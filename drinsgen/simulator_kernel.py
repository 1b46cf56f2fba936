"""Compiled CPU kernel of the truth propagation over one chunk (:class:`TruthSimulator`).

Per trajectory and step k (t_k → t_{k+1}), with the standard-normal draws n_k::

    g_{k+1} = a ⊙ g_k + q ⊙ n_k^GM                         (Gauss-Markov instability)
    b_{k+1} = b_residual + g_{k+1} + f(t_{k+1})             (bias: residual, instability, fault)
    x_{k+1} = A_k x_k + G_k^s b_k + [σ_g n_k^g; σ_a n_k^a; 0]   per system s
    z_{k+1} = x_{k+1}[plus] − x_{k+1}[minus] + σ_z ⊙ n_k^z   (observation)

Eagerly this is a dozen small PyTorch calls per step over the batch; here one trajectory
runs the whole chunk in registers and the trajectories run in parallel threads.  Every
trajectory executes the same arithmetic in the same order whatever the batch.  The
PyTorch loop in :meth:`TruthSimulator.step_chunk` is the reference it is tested against.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from . import lanes  # noqa: F401  (first: sets the vector width of the code generator)

_FLAGS = dict(cache=True, error_model="numpy", boundscheck=False)

N_GM, N_WHITE = 12, 12  # noise channels: GM (sensor order), white (sensor order), then z


@njit(parallel=True, **_FLAGS)
def truth_chunk(noise, gm_q, white_sd, obs_sd, gm_a, residual, fault, phi_aa, phi_ab, plus,
                minus, gm, bias, nav, x_out, z_out):
    """noise (B, n, 33); gm_q, white_sd, gm_a (12,) and obs_sd (m,) in SI; residual (B, 12);
    fault (B, n, 12) at t_{k+1}; phi_aa (n, 9, 9); phi_ab (n, 2, 9, 6); plus, minus (m,)
    joint-state indices (minus = 30: none).  State gm, bias (B, 12) and nav (B, 2, 9) is
    advanced in place; writes x_out (B, n, 30) and z_out (B, n, m)."""
    B, n = noise.shape[0], noise.shape[1]
    m = z_out.shape[2]
    for b in prange(B):
        g = np.empty(12)
        bprev = np.empty(12)
        bnew = np.empty(12)
        x = np.empty((2, 9))
        y = np.empty(9)
        xt = np.empty(31)
        xt[30] = 0.0
        for i in range(12):
            g[i] = gm[b, i]
            bprev[i] = bias[b, i]
        for s in range(2):
            for i in range(9):
                x[s, i] = nav[b, s, i]
        for k in range(n):
            for i in range(12):
                g[i] = gm_a[i] * g[i] + noise[b, k, i] * gm_q[i]
                bnew[i] = residual[b, i] + g[i] + fault[b, k, i]
            for s in range(2):
                for i in range(9):
                    acc = 0.0
                    for j in range(9):
                        acc += phi_aa[k, i, j] * x[s, j]
                    acc2 = 0.0
                    for j in range(3):  # ε_s, then ∇_s (sensor order: g1 g2 a1 a2)
                        acc2 += phi_ab[k, s, i, j] * bprev[3 * s + j]
                    for j in range(3):
                        acc2 += phi_ab[k, s, i, 3 + j] * bprev[6 + 3 * s + j]
                    if i < 3:  # gyro white noise → attitude
                        w = noise[b, k, N_GM + 3 * s + i] * white_sd[3 * s + i]
                    elif i < 6:  # accelerometer white noise → velocity
                        w = noise[b, k, N_GM + 6 + 3 * s + i - 3] * white_sd[6 + 3 * s + i - 3]
                    else:
                        w = 0.0
                    y[i] = acc + acc2 + w
                for i in range(9):
                    x[s, i] = y[i]
                    xt[15 * s + i] = y[i]
                for j in range(3):
                    xt[15 * s + 9 + j] = bnew[3 * s + j]
                    xt[15 * s + 12 + j] = bnew[6 + 3 * s + j]
            for i in range(30):
                x_out[b, k, i] = xt[i]
            for r in range(m):
                z_out[b, k, r] = xt[plus[r]] - xt[minus[r]] + noise[b, k, N_GM + N_WHITE + r] * obs_sd[r]
            for i in range(12):
                bprev[i] = bnew[i]
        for i in range(12):
            gm[b, i] = g[i]
            bias[b, i] = bprev[i]
        for s in range(2):
            for i in range(9):
                nav[b, s, i] = x[s, i]
