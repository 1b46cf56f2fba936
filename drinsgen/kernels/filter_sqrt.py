"""The square-root form of the filter's compiled kernel: U, upper triangular with P = U Uᵀ,
in the lane tiles in P's place.

The tiles, the lanes, the y basis, the blocks of Φ_y and the grouped inputs are explained
in :mod:`drinsgen.kernels.filter`, which re-exports :func:`run_tiles_sqrt` and
:func:`householder_lists`.  The time update forms W = [√λ Φ U, Q^½] (the navigation rows of
Φ U from Φ_y's sparse rows, the bias rows U's own) and makes it triangular by Householder
reflections from the right, row by row from the bottom; which columns each row folds in and
which rows above it a reflection reaches is found once per sparsity pattern by running the
sweep on booleans (:func:`householder_lists`): about 1.06·10⁴ multiply-adds per step where
a dense sweep would cost 4·10⁴.  Of those, 7.3·10³ are the bias random walk's: the Q^½
columns of the twelve bias states enter at the bottom of U, and each is folded into every
row above it (without them the sweep would cost 3.2·10³); the covariance form adds the same
Q for nothing.  The measurement update takes the nine observations one at a time (R is
diagonal) by Carlson's triangular update, three operations per entry and a square root and
a division per column, against one multiply-add per entry in the covariance form's
P⁻ − Wᵀ W.  A sum of dependent multiply-adds is bound by the latency of each (four
cycles), not by the throughput of the FMA units (two per cycle), so the kernel computes
independent sums side by side: four columns of Φ U, four rows reached by a reflection,
three rows of H Φ U, and Carlson's update row by row, two rows at a time, with the gain
kept in registers (each entry's operations in the same order, so the same bits as the
one-at-a-time loops; measured in docs/performance.md).
"""

from __future__ import annotations

import numpy as np
from numba import prange

from . import lanes
from .compiler import helper, kernel  # first: the code generator's settings
from .filter_common import N_NAV2, fading_factor, in_dtype, innovation, keep_unseen_sums
from .lanes import LANES


def householder_lists(f_nonzero: np.ndarray, driven: np.ndarray, unseen=()):
    """The sparsity of the square-root time update's sweep, found once by running it on
    the pattern of nonzeros instead of on numbers.

    The pre-array is W = [Φ U, Q^½] (30 × 60, the Q^½ column of state k at 30 + k).  Rows
    are made triangular from the bottom: row i's Householder reflection folds its entries
    left of the diagonal and in the Q^½ columns into W[i, i] and is applied to the rows
    above that have a nonzero in those columns, which fills them there.  Since U is upper
    triangular and Φ_y's bias rows are the identity, the bias rows start triangular and the
    navigation rows start at their first nonzero of Φ_y; but the fading of an unseen bias
    sum k (``unseen``) mixes rows 18 + k and 24 + k, which gives row 24 + k row 18 + k's
    nonzeros.

    Parameters
    ----------
    f_nonzero : (18, 30) bool, the nonzeros of Φ_y's navigation rows
    driven : the states with Q > 0
    unseen : the unseen bias sums k (:func:`drinsgen.estimation.filter.unseen_bias_sums`)

    Returns (hh_ptr (31,), hh_col, hr_ptr (31,), hr_row), unsigned (see :class:`SqrtTransition`).
    """
    pat = np.zeros((30, 60), bool)
    for i in range(N_NAV2):
        pat[i, np.nonzero(f_nonzero[i])[0][0]:30] = True
    for i in range(N_NAV2, 30):
        pat[i, i:30] = True
    for k in unseen:
        pat[N_NAV2 + 6 + k, N_NAV2 + k:30] = True
    pat[list(driven), [30 + k for k in driven]] = True
    cols, rows = [None] * 30, [None] * 30
    for i in range(29, -1, -1):
        nz = np.nonzero(pat[i])[0]
        fold = [int(c) for c in nz if c < i or c >= 30]
        reach = [rw for rw in range(i) if pat[rw, [i] + fold].any()]
        for rw in reach:
            pat[rw, [i] + fold] = True
        pat[i, fold] = False
        cols[i], rows[i] = [i] + fold, reach
    hh_ptr = np.cumsum([0] + [len(c) for c in cols]).astype(np.uint64)
    hr_ptr = np.cumsum([0] + [len(r) for r in rows]).astype(np.uint64)
    flat = lambda lists: np.array([v for li in lists for v in li], np.uint64)  # noqa: E731
    return hh_ptr, flat(cols), hr_ptr, flat(rows)


@helper()
def _run_tile_sqrt(tr, model, q_cols, q_sqrt, z, t, state, first, out):
    """n steps of the square-root form for tile t, the arguments as :func:`run_tiles_sqrt`'s:
    U (30, 30, L) upper triangular with P = U Uᵀ (``state.P``'s tile), advanced in place
    with x (30, L) and V (m, L); the outputs as the covariance form's tile writes them.
    The time update's Householder sweep gives W Θ = [U⁻, 0] for W = [√λ Φ U, Q^½]; the
    measurement update is Carlson's (Carlson 1973; Grewal & Andrews, *Kalman Filtering*,
    § 6.5), one observation at a time, whose sequential innovations δ_r and variances α_r
    give γᵀ S⁻¹ γ = Σ δ_r² / α_r."""
    F, f_ptr, f_col, f_end = tr.F, tr.f_ptr, tr.f_col, tr.f_end
    hh_ptr, hh_col, hr_ptr, hr_row = tr.hh_ptr, tr.hh_col, tr.hr_ptr, tr.hr_row
    h_ia, h_ib, h_va, h_vb = model.h_ia, model.h_ib, model.h_va, model.h_vb
    r, hqh, w, ceiling = model.r, model.hqh, model.w, model.ceiling
    theta_index, unseen, variant = model.theta_index, model.unseen, model.variant
    rho, beta, one, zero = model.forgetting, model.weakening, model.one, model.zero
    theta_scale, gamma_scale, theta_var_scale = model.theta_scale, model.gamma_scale, model.theta_var_scale
    L = LANES
    lo, hi = t * L, (t + 1) * L
    rows = lanes.tile_rows(t, z.shape[0])
    x, U, V = state.x[t], state.P[t], state.V[t]
    o_theta, o_gamma, o_svar, o_nis = out.theta[lo:hi], out.gamma[lo:hi], out.svar[lo:hi], out.nis[lo:hi]
    o_fading, o_pvar, keep_pvar = out.fading[lo:hi], out.pvar[lo:hi], out.keep_pvar
    n, m = z.shape[1], z.shape[2]
    dt = U.dtype
    two = one + one
    W = np.zeros((30, 60, L), dt)
    xm = np.empty((30, L), dt)
    gamma = np.empty((m, L), dt)
    sdiag = np.empty((m, L), dt)
    gain = np.empty((30, L), dt)
    sigma = np.empty((30, L), dt)
    eta = np.empty((30, L), dt)
    zeta = np.empty((30, L), dt)
    pdiag = np.empty((30, L), dt)
    lam = np.empty(L, dt)
    mdiag = np.empty((m, L), dt)
    nis_tile = np.empty((1, L), dt)
    first_step = first
    # unsigned index arithmetic (see the module docstring); a literal would make it float
    u0, u1, u2, u3, u4, u30 = (np.uint64(0), np.uint64(1), np.uint64(2), np.uint64(3), np.uint64(4),
                               np.uint64(30))
    for s in range(n):
        f_s = F[s]
        # x⁻ = Φ x (the bias states are constant)
        for i in range(N_NAV2):
            v = lanes.splat(zero)
            for kk in range(f_ptr[i], f_ptr[i + 1]):
                k = f_col[kk]
                v = lanes.fused_add_scaled(v, f_s[i, k], lanes.load1(x, k))
            lanes.store1(xm, i, v)
        for c in range(N_NAV2, 30):
            lanes.store1(xm, c, lanes.load1(x, c))
        # W = [Φ U, Q^½]: the navigation rows of Φ U (U upper triangular: U[k, c] = 0 for
        # k > c, so a row's sum stops at f_end[i, c]), the bias rows U's own; every other
        # entry of W was left exactly 0 by the previous sweep
        # Four columns at a time: a single sum is a chain of dependent multiply-adds, bound
        # by their latency; four independent ones keep the FMA units busy.  Each column's
        # terms are still added in the same order (its own range ends at f_end[i, c + q])
        for i in range(N_NAV2):
            lo = f_ptr[i]
            c = f_col[lo]
            while c + u3 < u30:
                c1_, c2_, c3_ = c + u1, c + u2, c + u3
                e0, e1, e2, e3 = f_end[i, c], f_end[i, c1_], f_end[i, c2_], f_end[i, c3_]
                v0 = lanes.splat(zero)
                v1 = lanes.splat(zero)
                v2 = lanes.splat(zero)
                v3 = lanes.splat(zero)
                for kk in range(lo, e0):
                    k = f_col[kk]
                    fk = f_s[i, k]
                    v0 = lanes.fused_add_scaled(v0, fk, lanes.load(U, k, c))
                    v1 = lanes.fused_add_scaled(v1, fk, lanes.load(U, k, c1_))
                    v2 = lanes.fused_add_scaled(v2, fk, lanes.load(U, k, c2_))
                    v3 = lanes.fused_add_scaled(v3, fk, lanes.load(U, k, c3_))
                for kk in range(e0, e1):
                    k = f_col[kk]
                    fk = f_s[i, k]
                    v1 = lanes.fused_add_scaled(v1, fk, lanes.load(U, k, c1_))
                    v2 = lanes.fused_add_scaled(v2, fk, lanes.load(U, k, c2_))
                    v3 = lanes.fused_add_scaled(v3, fk, lanes.load(U, k, c3_))
                for kk in range(e1, e2):
                    k = f_col[kk]
                    fk = f_s[i, k]
                    v2 = lanes.fused_add_scaled(v2, fk, lanes.load(U, k, c2_))
                    v3 = lanes.fused_add_scaled(v3, fk, lanes.load(U, k, c3_))
                for kk in range(e2, e3):
                    k = f_col[kk]
                    v3 = lanes.fused_add_scaled(v3, f_s[i, k], lanes.load(U, k, c3_))
                lanes.store(W, i, c, v0)
                lanes.store(W, i, c1_, v1)
                lanes.store(W, i, c2_, v2)
                lanes.store(W, i, c3_, v3)
                c += u4
            while c < u30:
                v = lanes.splat(zero)
                for kk in range(lo, f_end[i, c]):
                    k = f_col[kk]
                    v = lanes.fused_add_scaled(v, f_s[i, k], lanes.load(U, k, c))
                lanes.store(W, i, c, v)
                c += u1
        for i in range(N_NAV2, 30):
            for c in range(i, 30):
                lanes.store(W, i, c, lanes.load(U, i, c))
        # innovation and fading factor (eq. 14)
        innovation(z, rows, s, xm, h_ia, h_ib, h_va, h_vb, gamma)
        faded = False
        if variant == 0:
            for l in range(L):
                lam[l] = one
        else:
            # (H Φ P Φᵀ Hᵀ)_rr: the squared norm of row rr of H Φ U (Φ U is not triangular:
            # every column), three rows at a time (independent sums, as above)
            rr = 0
            while rr < m:
                r1, r2 = min(rr + 1, m - 1), min(rr + 2, m - 1)
                m0 = lanes.splat(zero)
                m1 = lanes.splat(zero)
                m2 = lanes.splat(zero)
                for c in range(30):
                    h0 = lanes.fused_scaled_sum(h_va[rr], lanes.load(W, h_ia[rr], c), h_vb[rr], lanes.load(W, h_ib[rr], c))
                    h1 = lanes.fused_scaled_sum(h_va[r1], lanes.load(W, h_ia[r1], c), h_vb[r1], lanes.load(W, h_ib[r1], c))
                    h2 = lanes.fused_scaled_sum(h_va[r2], lanes.load(W, h_ia[r2], c), h_vb[r2], lanes.load(W, h_ib[r2], c))
                    m0 = lanes.fused_add_mul(m0, h0, h0)
                    m1 = lanes.fused_add_mul(m1, h1, h1)
                    m2 = lanes.fused_add_mul(m2, h2, h2)
                lanes.store1(mdiag, rr, m0)
                lanes.store1(mdiag, r1, m1)  # a repeated last row stores the same sum
                lanes.store1(mdiag, r2, m2)
                rr += 3
            faded = fading_factor(gamma, mdiag, V, first_step, rho, beta, one, zero, w, hqh, r, lam)
        if faded:  # √λ Φ U (eq. 13); λ = 1 is exact and skips the pass
            sl = lanes.sqrt(lanes.load0(lam))
            for i in range(30):
                for c in range(30):
                    lanes.store(W, i, c, lanes.mul(lanes.load(W, i, c), sl))
            keep_unseen_sums(W, unseen, lam, one, False)
        first_step = False
        for kq in range(q_cols.shape[0]):
            k = q_cols[kq]
            for l in range(L):
                W[k, 30 + k, l] = q_sqrt[k]
        # the sweep: [√λ Φ U, Q^½] Θ = [U⁻, 0]; row i's reflection maps it onto α eᵢ with
        # α = ‖row‖ > 0, v = row − α eᵢ (its diagonal entry formed without cancellation)
        for i in range(29, -1, -1):
            c0, c1 = hh_ptr[i], hh_ptr[i + 1]
            off = lanes.splat(zero)
            for cc in range(c0 + 1, c1):
                wv = lanes.load(W, i, hh_col[cc])
                off = lanes.fused_add_mul(off, wv, wv)
            wii = lanes.load(W, i, i)
            alpha = lanes.sqrt(lanes.fused_add_mul(off, wii, wii))
            # v_i = w_ii − α, as −off / (w_ii + α) where w_ii > 0 (no cancellation); τ = 2 / vᵀv,
            # 0 for a row that is already α eᵢ (the unselected lanes' 0/0 are never used)
            vi = lanes.where_positive(wii, lanes.div(lanes.sub(lanes.splat(zero), off), lanes.add(wii, alpha)),
                                      lanes.sub(wii, alpha))
            vv = lanes.fused_add_mul(off, vi, vi)
            tau = lanes.where_positive(vv, lanes.div(lanes.splat(two), vv), lanes.splat(zero))
            # the rows the reflection reaches, four at a time (four independent dot products
            # sharing the loads of row i), then one at a time
            rk = hr_ptr[i]
            r_end = hr_ptr[i + 1]
            while rk + u3 < r_end:
                ra, rb, rc, rd = hr_row[rk], hr_row[rk + u1], hr_row[rk + u2], hr_row[rk + u3]
                da = lanes.mul(lanes.load(W, ra, i), vi)
                db = lanes.mul(lanes.load(W, rb, i), vi)
                dc = lanes.mul(lanes.load(W, rc, i), vi)
                dd = lanes.mul(lanes.load(W, rd, i), vi)
                for cc in range(c0 + 1, c1):
                    col = hh_col[cc]
                    wi = lanes.load(W, i, col)
                    da = lanes.fused_add_mul(da, lanes.load(W, ra, col), wi)
                    db = lanes.fused_add_mul(db, lanes.load(W, rb, col), wi)
                    dc = lanes.fused_add_mul(dc, lanes.load(W, rc, col), wi)
                    dd = lanes.fused_add_mul(dd, lanes.load(W, rd, col), wi)
                ta = lanes.mul(tau, da)
                tb = lanes.mul(tau, db)
                tc = lanes.mul(tau, dc)
                td = lanes.mul(tau, dd)
                lanes.store(W, ra, i, lanes.fused_sub_mul(lanes.load(W, ra, i), ta, vi))
                lanes.store(W, rb, i, lanes.fused_sub_mul(lanes.load(W, rb, i), tb, vi))
                lanes.store(W, rc, i, lanes.fused_sub_mul(lanes.load(W, rc, i), tc, vi))
                lanes.store(W, rd, i, lanes.fused_sub_mul(lanes.load(W, rd, i), td, vi))
                for cc in range(c0 + 1, c1):
                    col = hh_col[cc]
                    wi = lanes.load(W, i, col)
                    lanes.store(W, ra, col, lanes.fused_sub_mul(lanes.load(W, ra, col), ta, wi))
                    lanes.store(W, rb, col, lanes.fused_sub_mul(lanes.load(W, rb, col), tb, wi))
                    lanes.store(W, rc, col, lanes.fused_sub_mul(lanes.load(W, rc, col), tc, wi))
                    lanes.store(W, rd, col, lanes.fused_sub_mul(lanes.load(W, rd, col), td, wi))
                rk += u4
            if rk + u1 < r_end:  # two more
                ra, rb = hr_row[rk], hr_row[rk + u1]
                da = lanes.mul(lanes.load(W, ra, i), vi)
                db = lanes.mul(lanes.load(W, rb, i), vi)
                for cc in range(c0 + 1, c1):
                    col = hh_col[cc]
                    wi = lanes.load(W, i, col)
                    da = lanes.fused_add_mul(da, lanes.load(W, ra, col), wi)
                    db = lanes.fused_add_mul(db, lanes.load(W, rb, col), wi)
                ta = lanes.mul(tau, da)
                tb = lanes.mul(tau, db)
                lanes.store(W, ra, i, lanes.fused_sub_mul(lanes.load(W, ra, i), ta, vi))
                lanes.store(W, rb, i, lanes.fused_sub_mul(lanes.load(W, rb, i), tb, vi))
                for cc in range(c0 + 1, c1):
                    col = hh_col[cc]
                    wi = lanes.load(W, i, col)
                    lanes.store(W, ra, col, lanes.fused_sub_mul(lanes.load(W, ra, col), ta, wi))
                    lanes.store(W, rb, col, lanes.fused_sub_mul(lanes.load(W, rb, col), tb, wi))
                rk += u2
            for rk in range(rk, r_end):
                rw = hr_row[rk]
                d = lanes.mul(lanes.load(W, rw, i), vi)
                for cc in range(c0 + 1, c1):
                    col = hh_col[cc]
                    d = lanes.fused_add_mul(d, lanes.load(W, rw, col), lanes.load(W, i, col))
                t = lanes.mul(tau, d)
                lanes.store(W, rw, i, lanes.fused_sub_mul(lanes.load(W, rw, i), t, vi))
                for cc in range(c0 + 1, c1):
                    col = hh_col[cc]
                    lanes.store(W, rw, col, lanes.fused_sub_mul(lanes.load(W, rw, col), t, lanes.load(W, i, col)))
            lanes.store(W, i, i, alpha)
            for cc in range(c0 + 1, c1):
                lanes.store(W, i, hh_col[cc], lanes.splat(zero))
        for i in range(30):
            for c in range(i, 30):
                lanes.store(U, i, c, lanes.load(W, i, c))
        # S's diagonal, (H P⁻ Hᵀ)_rr + R_rr = ‖row rr of H U⁻‖² + R_rr
        # (three rows at a time; each row's own columns, from its first state on, in order)
        rr = 0
        while rr < m:
            r1, r2 = min(rr + 1, m - 1), min(rr + 2, m - 1)
            s0 = lanes.splat(r[rr])
            s1 = lanes.splat(r[r1])
            s2 = lanes.splat(r[r2])
            a0, a1, a2 = h_ia[rr], h_ia[r1], h_ia[r2]
            for c in range(min(a0, min(a1, a2)), 30):
                if c >= a0:
                    h0 = lanes.fused_scaled_sum(h_va[rr], lanes.load(U, a0, c), h_vb[rr], lanes.load(U, h_ib[rr], c))
                    s0 = lanes.fused_add_mul(s0, h0, h0)
                if c >= a1:
                    h1 = lanes.fused_scaled_sum(h_va[r1], lanes.load(U, a1, c), h_vb[r1], lanes.load(U, h_ib[r1], c))
                    s1 = lanes.fused_add_mul(s1, h1, h1)
                if c >= a2:
                    h2 = lanes.fused_scaled_sum(h_va[r2], lanes.load(U, a2, c), h_vb[r2], lanes.load(U, h_ib[r2], c))
                    s2 = lanes.fused_add_mul(s2, h2, h2)
            lanes.store1(sdiag, rr, s0)
            lanes.store1(sdiag, r1, s1)
            lanes.store1(sdiag, r2, s2)
            rr += 3
        # the update, one observation at a time (Carlson): U ← U⁺ column by column, K = k/α
        for i in range(30):
            lanes.store1(x, i, lanes.load1(xm, i))
        nis = lanes.splat(zero)
        for rr in range(m):
            ia, ib, va, vb = h_ia[rr], h_ib[rr], h_va[rr], h_vb[rr]
            # δ = z_r − h_r x, with x already updated by the observations before this one
            delta = lanes.sub(lanes.load_rows(z, rows, s, rr),
                              lanes.fused_scaled_sum(va, lanes.load1(x, ia), vb, lanes.load1(x, ib)))
            a = lanes.splat(r[rr])
            # columns left of the first state the row selects have σ = 0 and stay as they are;
            # column j's coefficients depend only on U's column j before the update and on
            # α_{j−1}, so they are found first, for every column
            for j in range(ia, 30):
                # σ_j = (Uᵀ hᵀ)_j;  α_j = α_{j−1} + σ_j²
                sg = lanes.fused_scaled_sum(va, lanes.load(U, ia, j), vb, lanes.load(U, ib, j))
                bt = a
                a = lanes.fused_add_mul(a, sg, sg)
                ig = lanes.div(lanes.splat(one), lanes.sqrt(lanes.mul(a, bt)))
                lanes.store1(sigma, j, sg)
                lanes.store1(eta, j, lanes.mul(bt, ig))
                lanes.store1(zeta, j, lanes.mul(sg, ig))
            # U_ij ← (α_{j−1} U_ij − σ_j k_i) / √(α_j α_{j−1});  k_i ← k_i + σ_j U_ij, over the
            # columns j ≥ max(i, first state) in order: row by row, k_i stays in registers
            # (a store fewer per entry), two rows at a time (independent chains)
            for i in range(u0, u30, u2):
                j0, j1 = max(i, ia), max(i + u1, ia)
                k0 = lanes.splat(zero)
                k1 = lanes.splat(zero)
                if j0 < j1:  # row i's diagonal, where row i + 1 has nothing
                    u = lanes.load(U, i, j0)
                    lanes.store(U, i, j0, lanes.fused_sub_mul(lanes.mul(lanes.load1(eta, j0), u),
                                                             lanes.load1(zeta, j0), k0))
                    k0 = lanes.fused_add_mul(k0, u, lanes.load1(sigma, j0))
                for j in range(j1, 30):
                    et, ze, sg = lanes.load1(eta, j), lanes.load1(zeta, j), lanes.load1(sigma, j)
                    q0 = lanes.load(U, i, j)
                    q1 = lanes.load(U, i + u1, j)
                    lanes.store(U, i, j, lanes.fused_sub_mul(lanes.mul(et, q0), ze, k0))
                    lanes.store(U, i + u1, j, lanes.fused_sub_mul(lanes.mul(et, q1), ze, k1))
                    k0 = lanes.fused_add_mul(k0, q0, sg)
                    k1 = lanes.fused_add_mul(k1, q1, sg)
                lanes.store1(gain, i, k0)
                lanes.store1(gain, i + u1, k1)
            # x = x + k δ / α;  γᵀ S⁻¹ γ = Σ δ² / α
            e = lanes.div(delta, a)
            for i in range(30):
                lanes.store1(x, i, lanes.fused_add_mul(lanes.load1(x, i), lanes.load1(gain, i), e))
            nis = lanes.fused_add_mul(nis, delta, e)
        lanes.store1(nis_tile, 0, nis)
        # the variance ceiling: P ← C P C, C = diag(c), is U ← C U (rows scaled)
        # (P's diagonal: the squared row norms of U, two rows at a time)
        over = False
        for i in range(0, 30, 2):
            u = lanes.load(U, i, i)
            p0 = lanes.fused_add_mul(lanes.splat(zero), u, u)
            p1 = lanes.splat(zero)
            for c in range(i + 1, 30):
                q0 = lanes.load(U, i, c)
                q1 = lanes.load(U, i + 1, c)
                p0 = lanes.fused_add_mul(p0, q0, q0)
                p1 = lanes.fused_add_mul(p1, q1, q1)
            lanes.store1(pdiag, i, p0)
            lanes.store1(pdiag, i + 1, p1)
            for l in range(L):
                over |= p0[l] > ceiling[i]
                over |= p1[l] > ceiling[i + 1]
        if over:
            for i in range(30):
                for l in range(L):
                    p = pdiag[i, l]
                    if p > ceiling[i]:
                        sc = np.sqrt(ceiling[i] / p)
                        for c in range(i, 30):
                            U[i, c, l] *= sc
                        pdiag[i, l] = p * sc * sc
        for l in range(L):
            for k in range(theta_index.shape[0]):
                o_theta[l, s, k] = np.float64(x[theta_index[k], l]) * theta_scale[k]
            for rr in range(m):
                o_gamma[l, s, rr] = np.float64(gamma[rr, l]) * gamma_scale[rr]
                o_svar[l, s, rr] = np.float64(sdiag[rr, l]) * gamma_scale[rr] * gamma_scale[rr]
            o_nis[l, s] = np.float64(nis_tile[0, l])
            o_fading[l, s] = np.float64(lam[l])
            if keep_pvar:
                for k in range(theta_index.shape[0]):
                    o_pvar[l, s, k] = np.float64(pdiag[theta_index[k], l]) * theta_var_scale[k]


@kernel(parallel=True, nogil=True)
def _run_tiles_sqrt(tr, model, q_cols, q_sqrt, z, state, first, out):
    """All tiles of the batch in parallel, the tuples passed on whole (as the covariance
    form's)."""
    for t in prange(state.x.shape[0]):
        # the index as int64, one signature of the tile (see the covariance form's)
        _run_tile_sqrt(tr, model, q_cols, q_sqrt, z, np.int64(t), state, first, out)


def run_tiles_sqrt(tr, model, q_cols, q_sqrt, z, state, first: bool, out):
    """One chunk of n steps of the square-root form for all tiles of the batch, in parallel.

    Parameters
    ----------
    tr : :class:`~drinsgen.kernels.filter.SqrtTransition` of the chunk
    model : :class:`~drinsgen.kernels.filter.FilterModel` (its ``q`` unused: Q enters as
        ``q_sqrt``)
    q_cols : the states Q drives, unsigned
    q_sqrt : (30,) Q^½'s diagonal, in the filter's dtype
    z, first : as :func:`drinsgen.kernels.filter_covariance.run_tiles`'s
    state : :class:`~drinsgen.kernels.filter.FilterState`, ``P`` holding U's tiles (tiles,
        30, 30, L), advanced in place
    out : :class:`~drinsgen.kernels.filter.FilterOutputs`, written (``failed`` and
        ``resets`` left alone: the square-root form has neither)"""
    _run_tiles_sqrt(tr, in_dtype(model), q_cols, q_sqrt, z, state, first, out)


__all__ = ["householder_lists", "run_tiles_sqrt"]
