"""Compiled CPU kernel of the unmodelled errors' per-step sums (:mod:`drinsgen.truth.unmodelled`).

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


__all__ = ["sensor_errors", "attitude_errors"]
