"""Compiled CPU kernels of the unmodelled errors (:mod:`drinsgen.truth.unmodelled`): the per-step
sums, the flicker's components and the wave flexure's second-order filter.

Per trajectory b, step k and sensor i (sensor order; triad t = i // 3, row r = i mod 3)::

    δ_i = ((E_t[r,0] u_{3t}(k) + E_t[r,1] u_{3t+1}(k)) + E_t[r,2] u_{3t+2}(k))
          + a_i |u_i|(k) + b_i^th e^{−t_k/τ} + flicker_i(coarse(k))        (sensor errors)

    g_s = e_α,s u_o,s(k) + e_β,s u_i,s(k) − Σ_c ν_s,c R_o,s(k)[:, c]     (gimbal, both systems)
    z_att += C_b^n(k) (g_1 − g_2 + β(k))                                  (observation)

summed in the order written, term by term as the eager reference
(:class:`~drinsgen.truth.unmodelled.UnmodelledErrors` with ``backend="torch"``) sums its
(B, n) planes, so both give the same bits.  The eager planes cost ≈ 0.6 µs per
trajectory-step (numpy, one thread, a dozen passes over (B, n) arrays); here each
trajectory is one pass, in parallel threads.

The two recursions, the flicker's components on their coarse grid and the wave flexure's
second-order filter, do the operations of their references
(:func:`~drinsgen.truth.unmodelled.flicker_steps_reference`: a Python loop over a chunk's
coarse intervals on (B, 12, K) arrays; :func:`~drinsgen.truth.unmodelled.flexure_filter_reference`:
``scipy.signal.lfilter``, whose import alone cost each command 0.75 s) in their order.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .compiler import kernel


@kernel(parallel=True, nogil=True)
def sensor_errors(use_matrix, e, u, use_asym, sf_a, u_abs, use_thermal, thermal, decay,
                  use_flicker, flicker, coarse, out):
    """out (B, n, 12) = the sums above.  e (B, 4, 3, 3) the triads' E = diag(k) + N;
    u, u_abs (12, n) the step-mean inputs and their absolute values; sf_a, thermal (B, 12);
    decay (n,); flicker (B, 12, M) per coarse interval, coarse (n,) its index per step.
    A term whose ``use_*`` is False is left out (its arrays may be empty)."""
    B, n = out.shape[0], out.shape[1]
    for b in prange(B):
        for k in range(n):
            for i in range(12):
                acc = 0.0
                if use_matrix:
                    t, r = i // 3, i % 3
                    acc = acc + e[b, t, r, 0] * u[3 * t, k]
                    acc = acc + e[b, t, r, 1] * u[3 * t + 1, k]
                    acc = acc + e[b, t, r, 2] * u[3 * t + 2, k]
                if use_asym:
                    acc = acc + sf_a[b, i] * u_abs[i, k]
                if use_thermal:
                    acc = acc + thermal[b, i] * decay[k]
                if use_flicker:
                    acc = acc + flicker[b, i, coarse[k]]
                out[b, k, i] = acc


@kernel(parallel=True, nogil=True)
def attitude_errors(use_gimbal, angles, bias, resolution, m_uo, m_ui, r_o, nonorth, use_beta,
                    beta, c_bn, out):
    """out[:, :, 0:3] += C_b^n (g_1 − g_2 + β).  angles (2, 2, n) the true outer and inner
    angles of both systems; bias (B, 2, 2) the encoders' zero errors; resolution (rad, 0:
    none); m_uo, m_ui (2, 3, n) the mounted directions of the two encoder errors; r_o
    (2, n, 3, 3) the mounted outer rotation; nonorth (B, 2, 3) ν; beta (B, 3, n) the
    flexure; c_bn (n, 3, 3)."""
    B, n = out.shape[0], out.shape[1]
    for b in prange(B):
        g = np.empty(3)
        body = np.empty(3)
        for k in range(n):
            for r in range(3):
                body[r] = 0.0
            if use_gimbal:
                for s in range(2):
                    a, be = angles[s, 0, k], angles[s, 1, k]
                    ra, rb = a + bias[b, s, 0], be + bias[b, s, 1]
                    if resolution > 0.0:
                        ra = np.round(ra / resolution) * resolution
                        rb = np.round(rb / resolution) * resolution
                    e_a, e_b = ra - a, rb - be
                    for r in range(3):
                        gr = e_a * m_uo[s, r, k] + e_b * m_ui[s, r, k]
                        for c in range(3):
                            gr = gr - nonorth[b, s, c] * r_o[s, k, r, c]
                        g[r] = gr
                    sign = 1.0 if s == 0 else -1.0
                    for r in range(3):
                        body[r] = body[r] + sign * g[r]
            if use_beta:
                for r in range(3):
                    body[r] = body[r] + beta[b, r, k]
            for r in range(3):
                acc = out[b, k, r]
                for c in range(3):
                    acc = acc + c_bn[k, r, c] * body[c]
                out[b, k, r] = acc


@kernel(parallel=True, nogil=True)
def flicker_steps(decay, scale, w, state, table):
    """The flicker's Gauss-Markov components over m more coarse intervals, per trajectory b,
    sensor i and component c::

        x_c(j + 1) = a_c x_c(j) + σ_c √(1 − a_c²) w_c(j)          (in that order of operations)
        table[b, i, j] = ((x_0(j) + x_1(j)) + …) + x_{K−1}(j)      (j = 0: the carried state)

    decay (K,) a_c; scale (12, K) σ_c √(1 − a_c²); w (B, m, 12, K) standard normals; state
    (B, 12, K) the components at the last interval, advanced in place to the m-th new one;
    table (B, 12, m + 1) written."""
    B, m, K = w.shape[0], w.shape[1], w.shape[3]
    for b in prange(B):
        for i in range(12):
            acc = state[b, i, 0]
            for c in range(1, K):
                acc = acc + state[b, i, c]
            table[b, i, 0] = acc
            for j in range(m):
                acc = 0.0
                for c in range(K):
                    x = decay[c] * state[b, i, c] + w[b, j, i, c] * scale[i, c]
                    state[b, i, c] = x
                    acc = x if c == 0 else acc + x
                table[b, i, j + 1] = acc


@kernel(parallel=True, nogil=True)
def second_order_filter(b, a, x, z, y):
    """y = the IIR filter b(q⁻¹) / a(q⁻¹) of x along its last axis, in the direct form II
    transposed with the operations in the order of ``scipy.signal.lfilter`` (the reference,
    the same bits)::

        y(k)   = z_0 + b_0 x(k)
        z_0   ← (z_1 + x(k) b_1) − y(k) a_1
        z_1   ← x(k) b_2 − y(k) a_2

    b, a (3,) with a_0 = 1; x, y (B, R, n); z (B, R, 2) the delays, advanced in place (the
    ``zi`` / ``zf`` of lfilter)."""
    B, R, n = x.shape[0], x.shape[1], x.shape[2]
    for p in prange(B):
        for r in range(R):
            z0, z1 = z[p, r, 0], z[p, r, 1]
            for k in range(n):
                xk = x[p, r, k]
                yk = z0 + b[0] * xk
                z0 = (z1 + xk * b[1]) - yk * a[1]
                z1 = xk * b[2] - yk * a[2]
                y[p, r, k] = yk
            z[p, r, 0], z[p, r, 1] = z0, z1


__all__ = ["sensor_errors", "attitude_errors", "flicker_steps", "second_order_filter"]
