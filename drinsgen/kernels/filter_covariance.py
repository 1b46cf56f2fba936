"""The covariance form of the filter's compiled kernel: P itself in the lane tiles.

The tiles, the lanes, the y basis, the blocks of Φ_y and the grouped inputs are explained
in :mod:`drinsgen.kernels.filter`, which re-exports :func:`run_tiles`.  The products use the
structure of Φ_y::

    Y = Φ_y[:18] P:   Y_d = A P_d + G₁ P_b₁ − G₂ P_b₂,   Y_s = A P_s + G₁ P_b₁ + G₂ P_b₂
    (Φ P Φᵀ)_nav,nav = Y Φ_y[:18]ᵀ        (the same form; upper triangle, mirrored)
    (Φ P Φᵀ)_nav,b = Y[:, 18:],  (Φ P Φᵀ)_b,b = P_b,b

so a difference row and its common mode share A's coefficients and the two bias sums,
and each skips the other's navigation columns: for the paper's ship 2·52 + 38 + 38 = 180
multiply-adds per column of Y, half the 360 of the rows of a dense T Φ Tᵀ (whose
A₋ = (A₁ − A₂)/2 is zero but for rounding, so each row pair multiplied the union of its
two rows' columns).  H selects one or two states per row, so H P Hᵀ and H P are gathers.
The update uses the Cholesky factor of S (S = L Lᵀ, W = L⁻¹ H P⁻,
ν = L⁻¹ γ, x = x⁻ + Wᵀν, P = P⁻ − Wᵀ W, only the upper triangle computed, in 3 × 3
blocks); no matrix is inverted, only the 9 pivots of L are.  P stays exactly symmetric
because each entry is computed once and mirrored.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from . import lanes
from .compiler import helper, kernel  # first: the code generator's settings
from .filter_common import (N_NAV2, N_PAIRS, fading_factor, in_dtype, innovation,
                            keep_unseen_sums, shared_gain)
from .lanes import LANES


@helper()
def _predict_state(a_s, g_s, pat_ptr, pat_col, x, xm, zero):
    """x⁻ = Φ x into xm (30, L), from x (30, L) and one step's blocks of Φ_y (``a_s``
    (9, 9), ``g_s`` (9, 30), their column lists as :class:`~drinsgen.kernels.filter.
    Transition`'s): d⁻ = A d + g₁ − g₂, s⁻ = A s + g₁ + g₂ (g_i = G_i b_i), the bias states
    constant."""
    for i in range(N_PAIRS):
        vd = lanes.splat(zero)
        vs = lanes.splat(zero)
        for kk in range(pat_ptr[0, i], pat_ptr[0, i + 1]):
            k, k2 = pat_col[0, kk], pat_col[1, kk]
            vd = lanes.fused_add_scaled(vd, a_s[i, k], lanes.load1(x, k))
            vs = lanes.fused_add_scaled(vs, a_s[i, k], lanes.load1(x, k2))
        g1 = lanes.splat(zero)
        for kk in range(pat_ptr[1, i], pat_ptr[1, i + 1]):
            k = pat_col[2, kk]
            g1 = lanes.fused_add_scaled(g1, g_s[i, k], lanes.load1(x, k))
        g2 = lanes.splat(zero)
        for kk in range(pat_ptr[2, i], pat_ptr[2, i + 1]):
            k = pat_col[3, kk]
            g2 = lanes.fused_add_scaled(g2, g_s[i, k], lanes.load1(x, k))
        lanes.store1(xm, i, lanes.sub(lanes.add(vd, g1), g2))
        lanes.store1(xm, i + N_PAIRS, lanes.add(lanes.add(vs, g1), g2))
    for c in range(N_NAV2, 30):
        lanes.store1(xm, c, lanes.load1(x, c))


@helper()
def _write_outputs(s, x, gamma, sdiag, nu, lam, pdiag, model, out, lo):
    """Step s's outputs of the tile whose first trajectory is ``lo``, float64 SI, from its
    state x (30, L), innovation γ and ν = L⁻¹ γ (m, L), S's diagonal (m, L), fading factor
    (L,) and the variances of θ's states (12, L, read if ``out.keep_pvar``).  For the shared
    tiles (:func:`_run_tile_shared`); :func:`_run_tile` writes the same loop out, because
    with this helper in it the filter ran at 0.96-0.98x (three in-process comparisons, the
    order alternating)."""
    theta_index, theta_scale = model.theta_index, model.theta_scale
    gamma_scale, theta_var_scale = model.gamma_scale, model.theta_var_scale
    m = gamma.shape[0]
    for l in range(LANES):
        b = lo + l
        for k in range(theta_index.shape[0]):
            out.theta[b, s, k] = np.float64(x[theta_index[k], l]) * theta_scale[k]
        nis = 0.0
        for rr in range(m):
            out.gamma[b, s, rr] = np.float64(gamma[rr, l]) * gamma_scale[rr]
            out.svar[b, s, rr] = np.float64(sdiag[rr, l]) * gamma_scale[rr] * gamma_scale[rr]
            nis += np.float64(nu[rr, l]) * np.float64(nu[rr, l])
        out.nis[b, s] = nis
        out.fading[b, s] = np.float64(lam[l])
        if out.keep_pvar:
            for k in range(theta_index.shape[0]):
                out.pvar[b, s, k] = np.float64(pdiag[k, l]) * theta_var_scale[k]


@helper()
def _run_tile(tr, model, z, t, state, first, out, gain):
    """n steps of tile t, the arguments as :func:`run_tiles`'s.  The tile takes its own
    slices: x (30, L), P (30, 30, L) and V (m, L) of ``state``, advanced in place, and its
    lanes' trajectories t·L … (t + 1)·L − 1 of ``out`` (``failed`` and ``resets`` (L,) count
    per lane); Φ_y's blocks and their column lists as :class:`~drinsgen.kernels.filter.
    Transition` describes them.  Each output is the filter's value times its scale, float64
    SI: svar S's diagonal (gamma_scale²), nis γᵀ S⁻¹ γ = νᵀν; given a ``gain`` (else None),
    the gain it records for the tiles that share it (:func:`_run_tile_shared`)."""
    A, G, pat_ptr, pat_col = tr.A, tr.G, tr.pat_ptr, tr.pat_col
    h_ia, h_ib, h_va, h_vb = model.h_ia, model.h_ib, model.h_va, model.h_vb
    r, q, hqh, w, ceiling = model.r, model.q, model.hqh, model.w, model.ceiling
    theta_index, unseen, variant = model.theta_index, model.unseen, model.variant
    rho, beta, one, zero = model.forgetting, model.weakening, model.one, model.zero
    theta_scale, gamma_scale, theta_var_scale = model.theta_scale, model.gamma_scale, model.theta_var_scale
    L = LANES
    lo, hi = t * L, (t + 1) * L
    rows = lanes.tile_rows(t, z.shape[0])
    x, P, V, failed, resets = state.x[t], state.P[t], state.V[t], out.failed[t], out.resets[t]
    o_theta, o_gamma, o_svar, o_nis = out.theta[lo:hi], out.gamma[lo:hi], out.svar[lo:hi], out.nis[lo:hi]
    o_fading, o_pvar, keep_pvar = out.fading[lo:hi], out.pvar[lo:hi], out.keep_pvar
    n, m = z.shape[1], z.shape[2]
    dt = P.dtype
    Y = np.empty((N_NAV2, 30, L), dt)
    # Φ P Φᵀ overwrites P once Y = U P is formed (the bias block is unchanged, so P⁻ needs
    # no copy of it), and W = L⁻¹ H P⁻ overwrites H P⁻ row by row: two arrays and a copy
    # pass fewer per tile and step (the filter alone 1.13× faster, the same bits)
    Pm = P
    xm = np.empty((30, L), dt)
    HP = np.empty((m, 30, L), dt)
    Lc = np.empty((m, m, L), dt)
    inv_pivot = np.empty((m, L), dt)
    W = HP
    gamma = np.empty((m, L), dt)
    nu = np.empty((m, L), dt)
    sdiag = np.empty((m, L), dt)
    lam = np.empty(L, dt)
    mdiag = np.empty((m, L), dt)
    scale = np.empty((30, L), dt)
    Pm2 = Pm.reshape((30, 30 * L))
    HP2 = HP.reshape((m, 30 * L))
    first_step = first
    for s in range(n):
        a_s, g_s = A[s], G[s]
        _predict_state(a_s, g_s, pat_ptr, pat_col, x, xm, zero)
        # Y = U P, U = Φ_y[:18]: row i (a difference) is A P_d + G₁ P_b₁ − G₂ P_b₂ and row
        # i + 9 (its common mode) A P_s + G₁ P_b₁ + G₂ P_b₂, so the pair shares A's scalars
        # and the two bias sums (written out: as an inlined helper they ran 0.90-0.95x).
        # Three columns at a time; columns outermost: P (115 kB in float64) does not fit
        # the level-1 cache, its three columns (12 kB) do, and all nine row pairs read them
        for j in range(0, 30, 3):
            for i in range(N_PAIRS):
                i2 = i + N_PAIRS
                a0 = lanes.splat(zero)
                a1 = lanes.splat(zero)
                a2 = lanes.splat(zero)
                b0 = lanes.splat(zero)
                b1 = lanes.splat(zero)
                b2 = lanes.splat(zero)
                for kk in range(pat_ptr[0, i], pat_ptr[0, i + 1]):
                    k, k2 = pat_col[0, kk], pat_col[1, kk]
                    ua = a_s[i, k]
                    a0 = lanes.fused_add_scaled(a0, ua, lanes.load(P, k, j))
                    a1 = lanes.fused_add_scaled(a1, ua, lanes.load(P, k, j + 1))
                    a2 = lanes.fused_add_scaled(a2, ua, lanes.load(P, k, j + 2))
                    b0 = lanes.fused_add_scaled(b0, ua, lanes.load(P, k2, j))
                    b1 = lanes.fused_add_scaled(b1, ua, lanes.load(P, k2, j + 1))
                    b2 = lanes.fused_add_scaled(b2, ua, lanes.load(P, k2, j + 2))
                c0 = lanes.splat(zero)
                c1 = lanes.splat(zero)
                c2 = lanes.splat(zero)
                for kk in range(pat_ptr[1, i], pat_ptr[1, i + 1]):
                    k = pat_col[2, kk]
                    ug = g_s[i, k]
                    c0 = lanes.fused_add_scaled(c0, ug, lanes.load(P, k, j))
                    c1 = lanes.fused_add_scaled(c1, ug, lanes.load(P, k, j + 1))
                    c2 = lanes.fused_add_scaled(c2, ug, lanes.load(P, k, j + 2))
                a0 = lanes.add(a0, c0)
                a1 = lanes.add(a1, c1)
                a2 = lanes.add(a2, c2)
                b0 = lanes.add(b0, c0)
                b1 = lanes.add(b1, c1)
                b2 = lanes.add(b2, c2)
                c0 = lanes.splat(zero)
                c1 = lanes.splat(zero)
                c2 = lanes.splat(zero)
                for kk in range(pat_ptr[2, i], pat_ptr[2, i + 1]):
                    k = pat_col[3, kk]
                    ug = g_s[i, k]
                    c0 = lanes.fused_add_scaled(c0, ug, lanes.load(P, k, j))
                    c1 = lanes.fused_add_scaled(c1, ug, lanes.load(P, k, j + 1))
                    c2 = lanes.fused_add_scaled(c2, ug, lanes.load(P, k, j + 2))
                lanes.store(Y, i, j, lanes.sub(a0, c0))
                lanes.store(Y, i, j + 1, lanes.sub(a1, c1))
                lanes.store(Y, i, j + 2, lanes.sub(a2, c2))
                lanes.store(Y, i2, j, lanes.add(b0, c0))
                lanes.store(Y, i2, j + 1, lanes.add(b1, c1))
                lanes.store(Y, i2, j + 2, lanes.add(b2, c2))
        # (Φ P Φᵀ)_ij = Σ_k U_ik Y_jk for the navigation block, upper triangle, in the same
        # form as Y; each entry is computed once and mirrored at once, so P⁻ stays exactly
        # symmetric.  Rows of Y outermost: one row (4 kB) serves every row pair i ≤ j, and
        # its bias columns are the cross block (Φ P Φᵀ)_nav,b while it is in the level-1
        # cache (the bias block is P's own, unchanged)
        for j in range(N_NAV2):
            for c in range(N_NAV2, 30):
                v = lanes.load(Y, j, c)
                lanes.store(Pm, j, c, v)
                lanes.store(Pm, c, j, v)
            for i in range(min(j + 1, N_PAIRS)):
                i2 = i + N_PAIRS
                both = j >= i2
                a0 = lanes.splat(zero)
                b0 = lanes.splat(zero)
                for kk in range(pat_ptr[0, i], pat_ptr[0, i + 1]):
                    k, k2 = pat_col[0, kk], pat_col[1, kk]
                    ua = a_s[i, k]
                    a0 = lanes.fused_add_scaled(a0, ua, lanes.load(Y, j, k))
                    if both:
                        b0 = lanes.fused_add_scaled(b0, ua, lanes.load(Y, j, k2))
                c0 = lanes.splat(zero)
                for kk in range(pat_ptr[1, i], pat_ptr[1, i + 1]):
                    k = pat_col[2, kk]
                    c0 = lanes.fused_add_scaled(c0, g_s[i, k], lanes.load(Y, j, k))
                a0 = lanes.add(a0, c0)
                b0 = lanes.add(b0, c0)
                c0 = lanes.splat(zero)
                for kk in range(pat_ptr[2, i], pat_ptr[2, i + 1]):
                    k = pat_col[3, kk]
                    c0 = lanes.fused_add_scaled(c0, g_s[i, k], lanes.load(Y, j, k))
                a0 = lanes.sub(a0, c0)
                lanes.store(Pm, i, j, a0)
                lanes.store(Pm, j, i, a0)
                if both:
                    b0 = lanes.add(b0, c0)
                    lanes.store(Pm, i2, j, b0)
                    lanes.store(Pm, j, i2, b0)
        # innovation and fading factor (eq. 14)
        innovation(z, rows, s, xm, h_ia, h_ib, h_va, h_vb, gamma)
        faded = False
        if variant == 0:
            for l in range(L):
                lam[l] = one
        else:
            for rr in range(m):
                ia, ib, va, vb = h_ia[rr], h_ib[rr], h_va[rr], h_vb[rr]
                # (H P⁻ Hᵀ)_rr before the fading, from the two states row rr selects
                lanes.store1(mdiag, rr, lanes.add(
                    lanes.scale(va, lanes.add(lanes.scale(va, lanes.load(Pm, ia, ia)),
                                              lanes.scale(vb, lanes.load(Pm, ia, ib)))),
                    lanes.scale(vb, lanes.add(lanes.scale(va, lanes.load(Pm, ib, ia)),
                                              lanes.scale(vb, lanes.load(Pm, ib, ib))))))
            faded = fading_factor(gamma, mdiag, V, first_step, rho, beta, one, zero, w, hqh, r, lam)
        # P⁻ = λ Φ P Φᵀ (Q is added below); most steps have λ = 1 in every lane, and
        # multiplying by 1 is exact, so those skip the pass
        if faded:
            lv = lanes.load0(lam)
            for i in range(30):
                for j in range(30):
                    lanes.store(Pm, i, j, lanes.mul(lanes.load(Pm, i, j), lv))
            keep_unseen_sums(Pm, unseen, lam, one, True)
        first_step = False
        for i in range(30):
            qi = q[i]
            for l in range(L):
                Pm[i, i, l] += qi
        # H P⁻ (gathers) and S = H P⁻ Hᵀ + R, lower triangle
        for rr in range(m):
            ia, ib, va, vb = h_ia[rr], h_ib[rr], h_va[rr], h_vb[rr]
            for jl in range(30 * L):
                HP2[rr, jl] = lanes.fma(va, Pm2[ia, jl], vb * Pm2[ib, jl])
        for rr in range(m):
            for cc in range(rr + 1):
                lanes.store(Lc, rr, cc, lanes.fused_scaled_sum(h_va[cc], lanes.load(HP, rr, h_ia[cc]),
                                                         h_vb[cc], lanes.load(HP, rr, h_ib[cc])))
            for l in range(L):
                Lc[rr, rr, l] += r[rr]
            lanes.store1(sdiag, rr, lanes.load(Lc, rr, rr))  # before Cholesky overwrites it
        # Cholesky S = L Lᵀ in place (column by column)
        for jc in range(m):
            v = lanes.load(Lc, jc, jc)
            for k in range(jc):
                lk = lanes.load(Lc, jc, k)
                v = lanes.fused_sub_mul(v, lk, lk)
            bad = False
            for l in range(L):
                bad |= not v[l] > zero  # also catches NaN
            if bad:  # the step fails (the caller raises); keep the numbers finite meanwhile
                for l in range(L):
                    if not v[l] > zero:
                        failed[l] = 1
                v = lanes.positive_or(v, one)
            piv = lanes.sqrt(v)
            lanes.store(Lc, jc, jc, piv)
            lanes.store1(inv_pivot, jc, lanes.div(lanes.splat(one), piv))
            ip = lanes.load1(inv_pivot, jc)
            for i in range(jc + 1, m):
                v = lanes.load(Lc, i, jc)
                for k in range(jc):
                    v = lanes.fused_sub_mul(v, lanes.load(Lc, i, k), lanes.load(Lc, jc, k))
                lanes.store(Lc, i, jc, lanes.mul(v, ip))
        # W = L⁻¹ H P⁻ and ν = L⁻¹ γ (forward substitution)
        for rr in range(m):
            ip = lanes.load1(inv_pivot, rr)
            for j in range(0, 30, 3):  # three columns at a time: independent sums
                v0 = lanes.load(HP, rr, j)
                v1 = lanes.load(HP, rr, j + 1)
                v2 = lanes.load(HP, rr, j + 2)
                for k in range(rr):
                    lk = lanes.load(Lc, rr, k)
                    v0 = lanes.fused_sub_mul(v0, lk, lanes.load(W, k, j))
                    v1 = lanes.fused_sub_mul(v1, lk, lanes.load(W, k, j + 1))
                    v2 = lanes.fused_sub_mul(v2, lk, lanes.load(W, k, j + 2))
                lanes.store(W, rr, j, lanes.mul(v0, ip))
                lanes.store(W, rr, j + 1, lanes.mul(v1, ip))
                lanes.store(W, rr, j + 2, lanes.mul(v2, ip))
            v = lanes.load1(gamma, rr)
            for k in range(rr):
                v = lanes.fused_sub_mul(v, lanes.load(Lc, rr, k), lanes.load1(nu, k))
            lanes.store1(nu, rr, lanes.mul(v, ip))
        # x = x⁻ + Wᵀ ν;  P = P⁻ − Wᵀ W (upper triangle, mirrored)
        for i in range(30):
            v = lanes.load1(xm, i)
            for rr in range(m):
                v = lanes.fused_add_mul(v, lanes.load(W, rr, i), lanes.load1(nu, rr))
            lanes.store1(x, i, v)
        # P = P⁻ − Wᵀ W on the upper triangle in 3 × 3 blocks: nine independent sums share
        # six loads of W per row of W (each entry is still the same sum in the same order)
        for i0 in range(0, 30, 3):
            for ii in range(i0, i0 + 3):  # the diagonal block's upper triangle
                for j in range(ii, i0 + 3):
                    v = lanes.load(Pm, ii, j)
                    for rr in range(m):
                        v = lanes.fused_sub_mul(v, lanes.load(W, rr, ii), lanes.load(W, rr, j))
                    lanes.store(P, ii, j, v)
                    lanes.store(P, j, ii, v)
            for j0 in range(i0 + 3, 30, 3):
                v00 = lanes.load(Pm, i0, j0)
                v01 = lanes.load(Pm, i0, j0 + 1)
                v02 = lanes.load(Pm, i0, j0 + 2)
                v10 = lanes.load(Pm, i0 + 1, j0)
                v11 = lanes.load(Pm, i0 + 1, j0 + 1)
                v12 = lanes.load(Pm, i0 + 1, j0 + 2)
                v20 = lanes.load(Pm, i0 + 2, j0)
                v21 = lanes.load(Pm, i0 + 2, j0 + 1)
                v22 = lanes.load(Pm, i0 + 2, j0 + 2)
                for rr in range(m):
                    w0 = lanes.load(W, rr, i0)
                    w1 = lanes.load(W, rr, i0 + 1)
                    w2 = lanes.load(W, rr, i0 + 2)
                    c0 = lanes.load(W, rr, j0)
                    c1 = lanes.load(W, rr, j0 + 1)
                    c2 = lanes.load(W, rr, j0 + 2)
                    v00 = lanes.fused_sub_mul(v00, w0, c0)
                    v01 = lanes.fused_sub_mul(v01, w0, c1)
                    v02 = lanes.fused_sub_mul(v02, w0, c2)
                    v10 = lanes.fused_sub_mul(v10, w1, c0)
                    v11 = lanes.fused_sub_mul(v11, w1, c1)
                    v12 = lanes.fused_sub_mul(v12, w1, c2)
                    v20 = lanes.fused_sub_mul(v20, w2, c0)
                    v21 = lanes.fused_sub_mul(v21, w2, c1)
                    v22 = lanes.fused_sub_mul(v22, w2, c2)
                lanes.store(P, i0, j0, v00)
                lanes.store(P, i0, j0 + 1, v01)
                lanes.store(P, i0, j0 + 2, v02)
                lanes.store(P, i0 + 1, j0, v10)
                lanes.store(P, i0 + 1, j0 + 1, v11)
                lanes.store(P, i0 + 1, j0 + 2, v12)
                lanes.store(P, i0 + 2, j0, v20)
                lanes.store(P, i0 + 2, j0 + 1, v21)
                lanes.store(P, i0 + 2, j0 + 2, v22)
                lanes.store(P, j0, i0, v00)
                lanes.store(P, j0 + 1, i0, v01)
                lanes.store(P, j0 + 2, i0, v02)
                lanes.store(P, j0, i0 + 1, v10)
                lanes.store(P, j0 + 1, i0 + 1, v11)
                lanes.store(P, j0 + 2, i0 + 1, v12)
                lanes.store(P, j0, i0 + 2, v20)
                lanes.store(P, j0 + 1, i0 + 2, v21)
                lanes.store(P, j0 + 2, i0 + 2, v22)
        # one scan of the diagonal tells whether either repair below is needed
        over = False
        lost = False
        for i in range(30):
            ci = ceiling[i]
            for l in range(L):
                p = P[i, i, l]
                over |= p > ci
                lost |= not p > zero
        # variance ceiling: congruence scaling P ← C P C, C = diag(c), c_i = min(1, √(ceil/P_ii))
        if over:
            for i in range(30):
                for l in range(L):
                    p = P[i, i, l]
                    scale[i, l] = np.sqrt(ceiling[i] / p) if p > ceiling[i] else one
            for i in range(30):
                si = lanes.load1(scale, i)
                for j in range(30):
                    # (c_i c_j) first: the same product for (i, j) and (j, i)
                    lanes.store(P, i, j, lanes.mul(lanes.load(P, i, j), lanes.mul(si, lanes.load1(scale, j))))
            lost = False  # scaling an infinite variance by 0 gives NaN: look again
            for i in range(30):
                for l in range(L):
                    lost |= not P[i, i, l] > zero
        # variance reset: a state whose variance rounding has driven to ≤ 0 (in float32, the
        # unobservable common modes after long fading) is restarted uncorrelated at its
        # ceiling, which keeps P positive semi-definite; in float64 this never happens
        if lost:
            for i in range(30):
                for l in range(L):
                    scale[i, l] = one if P[i, i, l] > zero else zero
            for i in range(30):
                for j in range(30):
                    for l in range(L):
                        if scale[i, l] == zero or scale[j, l] == zero:
                            P[i, j, l] = ceiling[i] if i == j else zero
            for l in range(L):
                for i in range(30):
                    if scale[i, l] == zero:
                        resets[l] += 1
                        break
        for l in range(L):
            for k in range(theta_index.shape[0]):
                o_theta[l, s, k] = np.float64(x[theta_index[k], l]) * theta_scale[k]
            nis = 0.0
            for rr in range(m):
                o_gamma[l, s, rr] = np.float64(gamma[rr, l]) * gamma_scale[rr]
                o_svar[l, s, rr] = np.float64(sdiag[rr, l]) * gamma_scale[rr] * gamma_scale[rr]
                nis += np.float64(nu[rr, l]) * np.float64(nu[rr, l])
            o_nis[l, s] = nis
            o_fading[l, s] = np.float64(lam[l])
            if keep_pvar:
                for k in range(theta_index.shape[0]):
                    o_pvar[l, s, k] = np.float64(P[theta_index[k], theta_index[k], l]) * theta_var_scale[k]
        if gain is not None:  # pruned by Numba where None: the general tile records nothing
            _record_gain(gain, s, W, Lc, inv_pivot, sdiag, P, theta_index, keep_pvar)


@helper()
def _record_gain(gain, s, W, Lc, inv_pivot, sdiag, P, theta_index, keep_pvar):
    """Step s's gain into ``gain`` (:class:`~drinsgen.kernels.filter_common.SharedGain`), from
    lane 0 of the tile, which stands for every lane: W (m, 30, L), the Cholesky factor Lc
    (m, m, L) and its inverse pivots (m, L), S's diagonal (m, L) and P (30, 30, L)."""
    for rr in range(W.shape[0]):
        for c in range(30):
            gain.W[s, rr, c] = W[rr, c, 0]
        for k in range(rr):
            gain.chol[s, rr, k] = Lc[rr, k, 0]
        gain.inv_pivot[s, rr] = inv_pivot[rr, 0]
        gain.sdiag[s, rr] = sdiag[rr, 0]
    if keep_pvar:
        for k in range(theta_index.shape[0]):
            gain.pdiag[s, k] = P[theta_index[k], theta_index[k], 0]


@helper()
def _run_tile_shared(tr, model, z, t, state, out, gain):
    """n steps of tile t of a plain Kalman filter (variant ``kf``) whose covariance every
    lane shares with the tile that recorded ``gain`` (:class:`~drinsgen.kernels.
    filter_common.SharedGain`): only the state is propagated and updated, with that tile's
    factors, in the same operations as :func:`_run_tile` (so the same bits); P is the
    recording tile's, copied in by the caller.  Arguments as :func:`_run_tile`'s."""
    A, G, pat_ptr, pat_col = tr.A, tr.G, tr.pat_ptr, tr.pat_col
    h_ia, h_ib, h_va, h_vb = model.h_ia, model.h_ib, model.h_va, model.h_vb
    one, zero = model.one, model.zero
    L = LANES
    rows = lanes.tile_rows(t, z.shape[0])
    x = state.x[t]
    n, m = z.shape[1], z.shape[2]
    dt = x.dtype
    xm = np.empty((30, L), dt)
    gamma = np.empty((m, L), dt)
    nu = np.empty((m, L), dt)
    sdiag = np.empty((m, L), dt)
    pdiag = np.empty((model.theta_index.shape[0], L), dt)
    lam = np.empty(L, dt)
    for l in range(L):
        lam[l] = one
    for s in range(n):
        _predict_state(A[s], G[s], pat_ptr, pat_col, x, xm, zero)
        innovation(z, rows, s, xm, h_ia, h_ib, h_va, h_vb, gamma)
        # ν = L⁻¹ γ, forward substitution with the shared factor S = L Lᵀ
        for rr in range(m):
            v = lanes.load1(gamma, rr)
            for k in range(rr):
                v = lanes.fused_sub_mul(v, lanes.splat(gain.chol[s, rr, k]), lanes.load1(nu, k))
            lanes.store1(nu, rr, lanes.mul(v, lanes.splat(gain.inv_pivot[s, rr])))
        # x = x⁻ + Wᵀ ν, W = L⁻¹ H P⁻ shared
        for i in range(30):
            v = lanes.load1(xm, i)
            for rr in range(m):
                v = lanes.fused_add_mul(v, lanes.splat(gain.W[s, rr, i]), lanes.load1(nu, rr))
            lanes.store1(x, i, v)
        for rr in range(m):
            lanes.store1(sdiag, rr, lanes.splat(gain.sdiag[s, rr]))
        if out.keep_pvar:
            for k in range(pdiag.shape[0]):
                lanes.store1(pdiag, k, lanes.splat(gain.pdiag[s, k]))
        _write_outputs(s, x, gamma, sdiag, nu, lam, pdiag, model, out, t * L)


@helper()
def _share_covariance(state, out):
    """After a shared chunk: every tile's P, and its lanes' failure and reset counts, are
    tile 0's (whose lanes all hold the same numbers)."""
    for t in range(1, state.P.shape[0]):
        for i in range(30):
            for j in range(30):
                for l in range(LANES):
                    state.P[t, i, j, l] = state.P[0, i, j, l]
        for l in range(LANES):
            out.failed[t, l] = out.failed[0, l]
            out.resets[t, l] = out.resets[0, l]


@kernel(parallel=True, nogil=True)
def _run_tiles(tr, model, z, state, first, out):
    """All tiles of the batch, in parallel: the tuples go to each tile whole, with its index
    (the tile, not this loop's body, reaches into them: :mod:`drinsgen.kernels.filter`)."""
    for t in prange(state.x.shape[0]):
        # the index as int64: Numba types this body twice, with a signed index and then the
        # parallel loop's unsigned one, and would compile the tile (most of the kernel's
        # compile time) for each
        _run_tile(tr, model, z, np.int64(t), state, first, out, None)


@kernel(parallel=True, nogil=True)
def _run_tiles_shared(tr, model, z, state, first, out, gain):
    """All tiles of a batch that shares one covariance (:func:`covariance_is_shared`): tile 0
    runs the whole filter and records its gain, then the others update their states with
    it, in parallel, and take its P."""
    _run_tile(tr, model, z, np.int64(0), state, first, out, gain)
    for t in prange(1, state.x.shape[0]):
        _run_tile_shared(tr, model, z, np.int64(t), state, out, gain)
    _share_covariance(state, out)


def covariance_is_shared(model, state) -> bool:
    """Whether a chunk may run with one gain for the whole batch: a plain Kalman filter
    (variant ``kf``: no fading, so P_k depends on Φ_k, Q, R and H alone, which are the
    batch's) over more than one tile, every lane's P bit for bit the same (a common P₀, and
    every chunk since run so).

    Parameters
    ----------
    model : :class:`~drinsgen.kernels.filter.FilterModel`
    state : :class:`~drinsgen.kernels.filter.FilterState` (tiles, …, L)

    Returns
    -------
    bool: whether :func:`run_tiles` runs the chunk with one gain.
    """
    P = state.P
    return (model.variant == 0 and P.shape[0] > 1
            and bool(np.array_equal(P, np.broadcast_to(P[:1, :, :, :1], P.shape))))


def run_tiles(tr, model, z, state, first: bool, out, shared: bool | None = None):
    """One chunk of n steps for all tiles of the batch, in parallel.

    Parameters
    ----------
    tr : :class:`~drinsgen.kernels.filter.Transition` of the chunk
    model : :class:`~drinsgen.kernels.filter.FilterModel`
    z : (B, n, m) the scaled observations, trajectory first (a padding lane reads the last
        trajectory's, as its state is a copy of that trajectory's)
    state : :class:`~drinsgen.kernels.filter.FilterState` (tiles, …, L), advanced in place
    first : whether this is the filter's first step (V starts from γγᵀ)
    out : :class:`~drinsgen.kernels.filter.FilterOutputs`, written: (tiles · L, …),
        trajectory first and padding lanes included; ``failed`` and ``resets`` (tiles, L)
    shared : whether to run the covariance once for the batch (by default
        :func:`covariance_is_shared`; the same bits either way, which the tests check by
        making that say False); True where it does not hold is refused

    ρ and β are given to the kernel in the filter's dtype, whatever the caller's."""
    if shared is None:
        shared = covariance_is_shared(model, state)
    elif shared and not covariance_is_shared(model, state):
        raise ValueError("shared=True needs variant kf and one P in every lane")
    if shared:
        _run_tiles_shared(tr, in_dtype(model), z, state, first, out,
                          shared_gain(z.shape[1], z.shape[2], state.P.dtype))
    else:
        _run_tiles(tr, in_dtype(model), z, state, first, out)


__all__ = ["run_tiles", "covariance_is_shared"]
