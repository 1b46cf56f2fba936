"""Compiled CPU kernel of the strong tracking filter: a whole chunk of steps per call.

The eager PyTorch step (:meth:`StrongTrackingFilter._step_structured`) makes about twenty
passes over the (B, 30, 30) covariances per step; at B = 1000 every pass moves megabytes,
so the step is bound by memory traffic, not arithmetic.  This kernel turns the loops
inside out: trajectories are grouped in tiles of :data:`LANES`, a tile's covariances
(30 × 30 × LANES) stay in the core's cache for all n steps of a chunk, and every scalar
operation of the textbook step runs on a whole tile at once, as the lane vectors of
:mod:`drinsgen.lanes` (16-tuples whose sums stay in registers, packed into SIMD
instructions by the SLP vectoriser, which is switched on while this kernel compiles) or,
for H P⁻, as long contiguous loops over rows of 30 × LANES values (the loop vectoriser).
Tiles run in parallel threads.

It is the same filter as the reference step, term for term, in the y basis of
:mod:`drinsgen.filter` (y = [d (9), s (9), b (12)]: navigation differences, common modes,
the 12 biases) and uses the structure of the joint model there::

    Φ_y = | A₊  A₋  G_d |    A± = (A₁ ± A₂)/2 (9, 9): half sum and half difference of
          | A₋  A₊  G_s |    the two systems' navigation blocks (both follow the same
          | 0   0   I   |    nominal motion, so A₋ vanishes but for rounding; it is kept,
                             as in the reference); G_d, G_s (9, 12): how the biases drive
                             d and s

    so rows i and i + 9 of U = Φ_y[:18] have the same nonzero columns (about 21 of 30);

    Y = Φ_y[:18] P                        (18 × 30: 18·30·21 multiply-adds)
    (Φ P Φᵀ)_nav,nav = Y Φ_y[:18]ᵀ        (upper triangle only, then mirrored)
    (Φ P Φᵀ)_nav,b = Y[:, 18:],  (Φ P Φᵀ)_b,b = P_b,b

H is a ±1/√2 selection of one or two states per row, so H P Hᵀ and H P are gathers.  The
update uses the Cholesky factor of S (S = L Lᵀ, W = L⁻¹ H P⁻, ν = L⁻¹ γ, x = x⁻ + Wᵀν,
P = P⁻ − Wᵀ W, only the upper triangle computed); no matrix is inverted, only the 9
pivots of L are.  P stays exactly symmetric because each entry is computed once and
mirrored.

Reproducibility: lanes never mix and every operation is plain IEEE arithmetic in a fixed
order, so a trajectory's bits do not depend on its tile, its lane or the batch size.
Fused multiply-adds are not allowed: with them, float32 trajectories came out different
in different lanes (the compiler fuses some lanes' operations and not others', or picks a
vector or a scalar version of a loop at run time by the arrays' addresses); a test checks
both dtypes.  The kernel is compiled by Numba on first use and cached on disk
(``__pycache__``).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from . import lanes
from .lanes import LANES

N_NAV2 = 18  # navigation states of both systems (the y basis puts them first)
N_PAIRS = 9  # row pairs (i, i + 9) of U: a navigation difference and its common mode

VARIANT_CODES = {"kf": 0, "stf": 1, "rnstf": 2}

_FLAGS = dict(cache=True, error_model="numpy", boundscheck=False)


@njit(**_FLAGS)
def _run_tile(U, nz_ptr, nz_col, z, rows, x, P, V, scalars, h_ia, h_ib, h_va, h_vb, r, q, hqh, w,
              ceiling, theta_index, variant, first, o_theta, o_gamma, o_fading, o_pvar, keep_pvar,
              failed, resets):
    """n steps for one tile.  U (n, 18, 30): the navigation rows of Φ_y, whose nonzero columns
    in rows i and i + 9 are among nz_col[nz_ptr[i]:nz_ptr[i+1]]; z (B, n, m): the observations
    of the whole batch, of which the tile's lanes are rows ``rows`` (L,); x (30, L); P (30, 30, L);
    V (m, L), updated in place; outputs, trajectory first (the layout the caller stores):
    o_theta (L, n, 12), o_gamma (L, n, m), o_fading (L, n), o_pvar (L, n, 12);
    ``failed`` and ``resets`` (L,) count per lane."""
    L = LANES
    n, m = z.shape[1], z.shape[2]
    dt = P.dtype
    rho, beta, one, zero = scalars[0], scalars[1], scalars[2], scalars[3]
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
    lam = np.empty(L, dt)
    trn = np.empty(L, dt)
    trm = np.empty(L, dt)
    scale = np.empty((30, L), dt)
    Pm2 = Pm.reshape((30, 30 * L))
    HP2 = HP.reshape((m, 30 * L))
    first_step = first
    for s in range(n):
        u = U[s]
        # x⁻ = Φ x (the bias states are constant)
        for i in range(N_NAV2):
            v = lanes.splat(zero)
            for kk in range(nz_ptr[i % N_PAIRS], nz_ptr[i % N_PAIRS + 1]):
                k = nz_col[kk]
                v = lanes.add_scaled(v, u[i, k], lanes.load1(x, k))
            lanes.store1(xm, i, v)
        for c in range(N_NAV2, 30):
            lanes.store1(xm, c, lanes.load1(x, c))
        # Y = U P.  Rows i and i + 9 of U (a navigation difference and its common mode) have
        # the same nonzero columns, so they share every load of P; three columns at a time
        # keep six independent lane-vector sums in registers.  Columns outermost: P (115 kB
        # in float64) does not fit the level-1 cache, its three columns (12 kB) do, and all
        # nine row pairs read them (1.12× the filter, the same sums in the same order)
        for j in range(0, 30, 3):
            for i in range(N_PAIRS):
                lo, hi = nz_ptr[i], nz_ptr[i + 1]
                i2 = i + N_PAIRS
                a0 = lanes.splat(zero)
                a1 = lanes.splat(zero)
                a2 = lanes.splat(zero)
                b0 = lanes.splat(zero)
                b1 = lanes.splat(zero)
                b2 = lanes.splat(zero)
                for kk in range(lo, hi):
                    k = nz_col[kk]
                    ua, ub = u[i, k], u[i2, k]
                    p0 = lanes.load(P, k, j)
                    p1 = lanes.load(P, k, j + 1)
                    p2 = lanes.load(P, k, j + 2)
                    a0 = lanes.add_scaled(a0, ua, p0)
                    a1 = lanes.add_scaled(a1, ua, p1)
                    a2 = lanes.add_scaled(a2, ua, p2)
                    b0 = lanes.add_scaled(b0, ub, p0)
                    b1 = lanes.add_scaled(b1, ub, p1)
                    b2 = lanes.add_scaled(b2, ub, p2)
                lanes.store(Y, i, j, a0)
                lanes.store(Y, i, j + 1, a1)
                lanes.store(Y, i, j + 2, a2)
                lanes.store(Y, i2, j, b0)
                lanes.store(Y, i2, j + 1, b1)
                lanes.store(Y, i2, j + 2, b2)
        # (Φ P Φᵀ)_ij = Σ_k U_ik Y_jk for the navigation block, upper triangle (row i + 9's
        # entries left of its diagonal are computed with row i's and dropped: each entry of
        # P⁻ is computed once, so P⁻ stays exactly symmetric).  Rows of Y outermost, for the
        # same reason as above: one row (4 kB) serves every row pair i ≤ j
        for j in range(N_NAV2):
            for i in range(min(j + 1, N_PAIRS)):
                lo, hi = nz_ptr[i], nz_ptr[i + 1]
                i2 = i + N_PAIRS
                a0 = lanes.splat(zero)
                b0 = lanes.splat(zero)
                for kk in range(lo, hi):
                    k = nz_col[kk]
                    y = lanes.load(Y, j, k)
                    a0 = lanes.add_scaled(a0, u[i, k], y)
                    b0 = lanes.add_scaled(b0, u[i2, k], y)
                lanes.store(Pm, i, j, a0)
                if j >= i2:
                    lanes.store(Pm, i2, j, b0)
        # mirror the upper triangle; the cross block (Φ P Φᵀ)_nav,b = Y[:, b]; the bias block
        # is P's own, unchanged
        for i in range(N_NAV2):
            for j in range(i + 1, N_NAV2):
                lanes.store(Pm, j, i, lanes.load(Pm, i, j))
            for c in range(N_NAV2, 30):
                v = lanes.load(Y, i, c)
                lanes.store(Pm, i, c, v)
                lanes.store(Pm, c, i, v)
        # innovation and fading factor (eq. 14); only the diagonals enter the traces
        for rr in range(m):
            hx = lanes.scaled_sum(h_va[rr], lanes.load1(xm, h_ia[rr]), h_vb[rr], lanes.load1(xm, h_ib[rr]))
            lanes.store1(gamma, rr, lanes.sub(lanes.load_rows(z, rows, s, rr), hx))
        if variant == 0:
            for l in range(L):
                lam[l] = one
        else:
            for l in range(L):
                trn[l] = zero
                trm[l] = zero
            for rr in range(m):
                ia, ib, va, vb = h_ia[rr], h_ib[rr], h_va[rr], h_vb[rr]
                wr, bias_r = w[rr], hqh[rr] + beta * r[rr]
                for l in range(L):
                    g2 = gamma[rr, l] * gamma[rr, l]
                    if first_step:
                        vr = g2
                    else:
                        vr = (rho * V[rr, l] + g2) / (one + rho)
                    V[rr, l] = vr
                    trn[l] += wr * (vr - bias_r)
                    m_r = va * (va * Pm[ia, ia, l] + vb * Pm[ia, ib, l]) \
                        + vb * (va * Pm[ib, ia, l] + vb * Pm[ib, ib, l])
                    trm[l] += wr * m_r
            for l in range(L):
                ratio = trn[l] / trm[l]
                lam[l] = ratio if ratio > one else one
            # P⁻ = λ Φ P Φᵀ (Q is added below); most steps have λ = 1 in every lane, and
            # multiplying by 1 is exact, so those skip the pass
            faded = False
            for l in range(L):
                if lam[l] != one:
                    faded = True
            if faded:
                lv = lanes.load0(lam)
                for i in range(30):
                    for j in range(30):
                        lanes.store(Pm, i, j, lanes.mul(lanes.load(Pm, i, j), lv))
        first_step = False
        for i in range(30):
            qi = q[i]
            for l in range(L):
                Pm[i, i, l] += qi
        # H P⁻ (gathers) and S = H P⁻ Hᵀ + R, lower triangle
        for rr in range(m):
            ia, ib, va, vb = h_ia[rr], h_ib[rr], h_va[rr], h_vb[rr]
            for jl in range(30 * L):
                HP2[rr, jl] = va * Pm2[ia, jl] + vb * Pm2[ib, jl]
        for rr in range(m):
            for cc in range(rr + 1):
                lanes.store(Lc, rr, cc, lanes.scaled_sum(h_va[cc], lanes.load(HP, rr, h_ia[cc]),
                                                         h_vb[cc], lanes.load(HP, rr, h_ib[cc])))
            for l in range(L):
                Lc[rr, rr, l] += r[rr]
        # Cholesky S = L Lᵀ in place (column by column)
        for jc in range(m):
            v = lanes.load(Lc, jc, jc)
            for k in range(jc):
                lk = lanes.load(Lc, jc, k)
                v = lanes.sub_mul(v, lk, lk)
            for l in range(L):
                d = v[l]
                if not d > zero:  # also catches NaN
                    failed[l] = 1
                    d = one
                piv = np.sqrt(d)
                Lc[jc, jc, l] = piv
                inv_pivot[jc, l] = one / piv
            ip = lanes.load1(inv_pivot, jc)
            for i in range(jc + 1, m):
                v = lanes.load(Lc, i, jc)
                for k in range(jc):
                    v = lanes.sub_mul(v, lanes.load(Lc, i, k), lanes.load(Lc, jc, k))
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
                    v0 = lanes.sub_mul(v0, lk, lanes.load(W, k, j))
                    v1 = lanes.sub_mul(v1, lk, lanes.load(W, k, j + 1))
                    v2 = lanes.sub_mul(v2, lk, lanes.load(W, k, j + 2))
                lanes.store(W, rr, j, lanes.mul(v0, ip))
                lanes.store(W, rr, j + 1, lanes.mul(v1, ip))
                lanes.store(W, rr, j + 2, lanes.mul(v2, ip))
            v = lanes.load1(gamma, rr)
            for k in range(rr):
                v = lanes.sub_mul(v, lanes.load(Lc, rr, k), lanes.load1(nu, k))
            lanes.store1(nu, rr, lanes.mul(v, ip))
        # x = x⁻ + Wᵀ ν;  P = P⁻ − Wᵀ W (upper triangle, mirrored)
        for i in range(30):
            v = lanes.load1(xm, i)
            for rr in range(m):
                v = lanes.add_mul(v, lanes.load(W, rr, i), lanes.load1(nu, rr))
            lanes.store1(x, i, v)
        for i in range(30):
            for j in range(i, 29, 2):  # two entries at a time share the loads of W[:, i]
                v0 = lanes.load(Pm, i, j)
                v1 = lanes.load(Pm, i, j + 1)
                for rr in range(m):
                    wi = lanes.load(W, rr, i)
                    v0 = lanes.sub_mul(v0, wi, lanes.load(W, rr, j))
                    v1 = lanes.sub_mul(v1, wi, lanes.load(W, rr, j + 1))
                lanes.store(P, i, j, v0)
                lanes.store(P, j, i, v0)
                lanes.store(P, i, j + 1, v1)
                lanes.store(P, j + 1, i, v1)
            if (30 - i) % 2 == 1:
                v = lanes.load(Pm, i, 29)
                for rr in range(m):
                    v = lanes.sub_mul(v, lanes.load(W, rr, i), lanes.load(W, rr, 29))
                lanes.store(P, i, 29, v)
                lanes.store(P, 29, i, v)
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
                o_theta[l, s, k] = x[theta_index[k], l]
            for rr in range(m):
                o_gamma[l, s, rr] = gamma[rr, l]
            o_fading[l, s] = lam[l]
            if keep_pvar:
                for k in range(theta_index.shape[0]):
                    o_pvar[l, s, k] = P[theta_index[k], theta_index[k], l]


@njit(parallel=True, nogil=True, **_FLAGS)
def run_tiles(U, nz_ptr, nz_col, z, x, P, V, scalars, h_ia, h_ib, h_va, h_vb, r, q, hqh, w,
              ceiling, theta_index, variant, first, o_theta, o_gamma, o_fading, o_pvar, keep_pvar,
              failed, resets):
    """All tiles of the batch, in parallel.  Leading dimension of x, P, V, ``failed`` and
    ``resets``: the tile; of z (B, n, m) and of the outputs: the trajectory (the outputs
    tiles · L, padding included; a padding lane reads the last trajectory's z, as its state
    is a copy of that trajectory's)."""
    L = LANES
    for t in prange(x.shape[0]):
        lo, hi = t * L, (t + 1) * L
        _run_tile(U, nz_ptr, nz_col, z, lanes.tile_rows(t, z.shape[0]), x[t], P[t], V[t], scalars, h_ia, h_ib, h_va, h_vb, r, q, hqh,
                  w, ceiling, theta_index, variant, first, o_theta[lo:hi], o_gamma[lo:hi],
                  o_fading[lo:hi], o_pvar[lo:hi], keep_pvar, failed[t], resets[t])


def to_tiles(a: np.ndarray, n_tiles: int) -> np.ndarray:
    """(B, …) → (tiles, …, L), padding the batch with copies of its last trajectory (so the
    padding lanes compute a real trajectory's numbers and can never fail on their own)."""
    B = a.shape[0]
    pad = n_tiles * LANES - B
    if pad:
        a = np.concatenate([a, np.repeat(a[-1:], pad, axis=0)], 0)
    a = a.reshape((n_tiles, LANES) + a.shape[1:])
    return np.ascontiguousarray(np.moveaxis(a, 1, -1))


def from_tiles(a: np.ndarray, B: int) -> np.ndarray:
    """(tiles, …, L) → (B, …)."""
    a = np.moveaxis(a, -1, 1)
    return a.reshape((-1,) + a.shape[2:])[:B]
