"""Compiled CPU kernels of the strong tracking filter, one per form of P: a whole chunk of
steps per call.

The eager PyTorch step (:meth:`StrongTrackingFilter.reference_step`, the specification this
kernel is tested against) makes a dozen batched passes over the (B, 30, 30) covariances per
step; at B = 1000 every pass moves megabytes, so that step is bound by memory traffic, not
arithmetic.  This kernel turns the loops
inside out: trajectories are grouped in tiles of :data:`LANES`, a tile's covariances
(30 × 30 × LANES) stay in the core's cache for all n steps of a chunk, and every scalar
operation of the textbook step runs on a whole tile at once, as the lane vectors of
:mod:`drinsgen.kernels.lanes` (16-tuples whose sums stay in registers, packed into SIMD
instructions by the SLP vectoriser, which :mod:`drinsgen.kernels.compiler` switches on for it) or,
for H P⁻, as long contiguous loops over rows of 30 × LANES values (the loop vectoriser).
Tiles run in parallel threads.

It is the same filter as the reference step, term for term, in the y basis of
:mod:`drinsgen.estimation.filter` (y = [d (9), s (9), b₁ (6), b₂ (6)]: navigation differences and
common modes, scaled by 1/√2, and the two systems' biases), and uses the structure of the
joint model there (:meth:`StrongTrackingFilter._navigation_blocks` forms the blocks)::

    Φ_y = | A   0   G₁  −G₂ |    A (9, 9): the navigation block, common to both systems
          | 0   A   G₁   G₂ |    (they follow the same nominal motion); G_i (9, 6): how
          | 0   0   I       |    system i's biases drive its navigation errors, / √2

    Y = Φ_y[:18] P:   Y_d = A P_d + G₁ P_b₁ − G₂ P_b₂,   Y_s = A P_s + G₁ P_b₁ + G₂ P_b₂
    (Φ P Φᵀ)_nav,nav = Y Φ_y[:18]ᵀ        (the same form; upper triangle, mirrored)
    (Φ P Φᵀ)_nav,b = Y[:, 18:],  (Φ P Φᵀ)_b,b = P_b,b

so a difference row and its common mode share A's coefficients and the two bias sums,
and each skips the other's navigation columns: for the paper's ship 2·52 + 38 + 38 = 180
multiply-adds per column of Y, half the 360 of the rows of a dense T Φ Tᵀ (whose
A₋ = (A₁ − A₂)/2 is zero but for rounding, so each row pair multiplied the union of its
two rows' columns).  H is a ±1/√2 selection of one or two states per row, so H P Hᵀ and H P
are gathers.  The update uses the Cholesky factor of S (S = L Lᵀ, W = L⁻¹ H P⁻,
ν = L⁻¹ γ, x = x⁻ + Wᵀν, P = P⁻ − Wᵀ W, only the upper triangle computed, in 3 × 3
blocks); no matrix is inverted, only the 9 pivots of L are.  P stays exactly symmetric
because each entry is computed once and mirrored.

The square-root form (:func:`_run_tile_sqrt`, tested against :meth:`StrongTrackingFilter.
reference_sqrt_step`) keeps the same tiles with U, upper triangular, in P's place.  Its
time update forms W = [√λ Φ U, Q^½] (the navigation rows of Φ U from Φ_y's sparse rows,
the bias rows U's own) and makes it triangular by Householder reflections from the right,
row by row from the bottom; which columns each row folds in and which rows above it a
reflection reaches is found once per sparsity pattern by running the sweep on booleans
(:func:`householder_lists`): about 1.06·10⁴ multiply-adds per step where a dense sweep
would cost 4·10⁴.  Of those, 7.3·10³ are the bias random walk's: the Q^½ columns of the
twelve bias states enter at the bottom of U, and each is folded into every row above it
(without them the sweep would cost 3.2·10³); the covariance form adds the same Q for
nothing.  Its measurement update takes the nine observations one at a time (R is
diagonal) by Carlson's triangular update, three operations per entry and a square root and
a division per column, against one multiply-add per entry in the covariance form's
P⁻ − Wᵀ W.  A sum of dependent multiply-adds is bound by the latency of each (four
cycles), not by the throughput of the FMA units (two per cycle), so the kernel computes
independent sums side by side: four columns of Φ U, four rows reached by a reflection,
three rows of H Φ U, and Carlson's update row by row, two rows at a time, with the gain
kept in registers (each entry's operations in the same order, so the same bits as the
one-at-a-time loops; measured in docs/performance.md).

Arithmetic and reproducibility.  The multiply-adds of the products are fused (one
rounding for a·b + c, :func:`drinsgen.kernels.lanes.fma`): the inner loops then issue one
instruction per multiply-add, with its load folded in, instead of two.  A fused
multiply-add is specified by IEEE 754 and asked for explicitly, lane by lane, while the
compiler itself never fuses (no ``fastmath``), so lanes never mix and every operation is
correctly rounded in a fixed order: a trajectory's bits do not depend on its tile, its
lane or the batch size (a test checks both dtypes; letting the compiler fuse as it likes
did break this in float32: it fused some lanes and not others).  On a CPU without FMA
instructions the fused operation is computed in software, slowly but with the same bits.
The indices the inner loops read from arrays (column lists, H's states, the tile's
trajectories) are unsigned: Numba wraps a signed index it cannot prove non-negative around,
a few integer instructions per access that cost as much as the arithmetic.  The kernel is
compiled by Numba on first use and cached on disk (``__pycache__``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import prange

from . import lanes
from .compiler import helper, kernel  # first: the code generator's settings
from .lanes import LANES

N_NAV2 = 18  # navigation states of both systems (the y basis puts them first)
N_PAIRS = 9  # row pairs (i, i + 9) of U: a navigation difference and its common mode

VARIANT_CODES = {"kf": 0, "stf": 1, "rnstf": 2}


class Transition(NamedTuple):
    """One chunk's Φ_y in the blocks the kernel uses (:meth:`StrongTrackingFilter.
    _navigation_blocks`): ``A`` (n, 9, 9), ``G`` (n, 9, 30), and the nonzero columns of their
    rows, ``pat_ptr`` (3, 10) into ``pat_col`` (4, 81), unsigned."""

    A: np.ndarray
    G: np.ndarray
    pat_ptr: np.ndarray
    pat_col: np.ndarray


class FilterModel(NamedTuple):
    """What stays fixed over a run, in the filter's dtype unless said: H as two (index,
    value) pairs per row (``h_ia``, ``h_ib`` unsigned, ``h_va``, ``h_vb``), the diagonals
    of R (``r``, m), Q (``q``, 30) and H Q Hᵀ (``hqh``, m), the fading weights Λ² (``w``,
    m), the variance ceiling (``ceiling``, 30), θ's states (``theta_index``, 12, unsigned),
    the unseen bias sums that the fading leaves alone (``unseen``, the k of b₁ₖ + b₂ₖ,
    unsigned), the variant (:data:`VARIANT_CODES`), the forgetting factor ρ and weakening factor β,
    ``one`` and ``zero`` in the filter's dtype (Numba would make a literal float64), and the
    output scales to float64 SI (``theta_scale`` (12,), ``gamma_scale`` (m,),
    ``theta_var_scale`` (12,), float64)."""

    h_ia: np.ndarray
    h_ib: np.ndarray
    h_va: np.ndarray
    h_vb: np.ndarray
    r: np.ndarray
    q: np.ndarray
    hqh: np.ndarray
    w: np.ndarray
    ceiling: np.ndarray
    theta_index: np.ndarray
    unseen: np.ndarray
    variant: int
    forgetting: np.floating
    weakening: np.floating
    one: np.floating
    zero: np.floating
    theta_scale: np.ndarray
    gamma_scale: np.ndarray
    theta_var_scale: np.ndarray


class FilterState(NamedTuple):
    """The lane tiles, advanced in place: ``x`` (tiles, 30, L), ``P`` (tiles, 30, 30, L),
    ``V`` (tiles, m, L)."""

    x: np.ndarray
    P: np.ndarray
    V: np.ndarray


class FilterOutputs(NamedTuple):
    """Written by the kernel, trajectory first (padding lanes included), float64 SI:
    ``theta`` (tiles·L, n, 12), ``gamma`` (…, n, m), ``svar`` (…, n, m) the diagonal of the
    innovation covariance S, ``nis`` (…, n) the normalised innovation squared γᵀ S⁻¹ γ,
    ``fading`` (…, n), ``pvar`` (…, n, 12) if ``keep_pvar`` (else (…, 1, 12)); ``failed``
    and ``resets`` (tiles, L) per lane."""

    theta: np.ndarray
    gamma: np.ndarray
    svar: np.ndarray
    nis: np.ndarray
    fading: np.ndarray
    pvar: np.ndarray
    keep_pvar: bool
    failed: np.ndarray
    resets: np.ndarray



@helper()
def _innovation(z, rows, s, xm, h_ia, h_ib, h_va, h_vb, gamma):
    """γ = z − H x⁻ into gamma (m, L): z (B, n, m) the batch's observations, of which the
    tile's lanes are rows ``rows``, at step s; xm (30, L) the predicted state; H as two
    (index, value) pairs per row."""
    for rr in range(gamma.shape[0]):
        hx = lanes.fused_scaled_sum(h_va[rr], lanes.load1(xm, h_ia[rr]), h_vb[rr], lanes.load1(xm, h_ib[rr]))
        lanes.store1(gamma, rr, lanes.sub(lanes.load_rows(z, rows, s, rr), hx))


@helper()
def _fading_factor(gamma, m_diag, V, first_step, rho, beta, one, zero, w, hqh, r, lam):
    """The fading factor of eq. 14 into lam (L,): V_k = (ρ V_{k−1} + γγᵀ)/(1 + ρ) (V_1 = γγᵀ;
    V (m, L) updated in place), N = Λ (V − H Q Hᵀ − β R) Λ, λ = max(1, tr N / tr M), from
    the innovation gamma (m, L) and M = H Φ P Φᵀ Hᵀ's diagonal m_diag (m, L) (only
    diagonals enter the traces; Λ² = w).  Returns whether any lane has λ ≠ 1."""
    tn = lanes.splat(zero)
    tm = lanes.splat(zero)
    for rr in range(gamma.shape[0]):
        g = lanes.load1(gamma, rr)
        g2 = lanes.mul(g, g)
        if first_step:
            vr = g2
        else:
            vr = lanes.div(lanes.add(lanes.scale(rho, lanes.load1(V, rr)), g2),
                           lanes.splat(one + rho))
        lanes.store1(V, rr, vr)
        tn = lanes.add(tn, lanes.scale(w[rr], lanes.sub(vr, lanes.splat(hqh[rr] + beta * r[rr]))))
        tm = lanes.add(tm, lanes.scale(w[rr], lanes.load1(m_diag, rr)))
    v = lanes.at_least(lanes.div(tn, tm), one)
    faded = False
    for l in range(LANES):
        lam[l] = v[l]
        if v[l] != one:
            faded = True
    return faded


@helper()
def _keep_unseen_sums(M, unseen, lam, one, columns):
    """After the fading pass has multiplied M (30, ≥ 30, L) by λ (covariance form: M = λ Φ P Φᵀ,
    ``columns``) or by √λ (square-root form: M = √λ Φ U), give the unseen bias sums their
    unfaded share back: S = √λ (I + c Π_E), c = 1/√λ − 1, Π_E = e eᵀ with
    e = (e_a + e_b)/√2 (a = 18 + k, b = 24 + k), so rows a and b (and, for P, then columns a
    and b) each gain c (v_a + v_b)/2.  No loop when there are none (the default)."""
    half = one / (one + one)
    cl = lanes.sub(lanes.div(lanes.splat(one), lanes.sqrt(lanes.load0(lam))), lanes.splat(one))
    for ku in range(unseen.shape[0]):
        a = N_NAV2 + unseen[ku]
        b = a + 6
        for j in range(30):
            pa, pb = lanes.load(M, a, j), lanes.load(M, b, j)
            u = lanes.mul(lanes.scale(half, lanes.add(pa, pb)), cl)
            lanes.store(M, a, j, lanes.add(pa, u))
            lanes.store(M, b, j, lanes.add(pb, u))
        if columns:
            for i in range(30):
                pa, pb = lanes.load(M, i, a), lanes.load(M, i, b)
                u = lanes.mul(lanes.scale(half, lanes.add(pa, pb)), cl)
                lanes.store(M, i, a, lanes.add(pa, u))
                lanes.store(M, i, b, lanes.add(pb, u))
            lanes.store(M, b, a, lanes.load(M, a, b))  # P⁻ stays exactly symmetric


@helper()
def _run_tile(A, G, pat_ptr, pat_col, z, rows, x, P, V, scalars, h_ia, h_ib, h_va, h_vb, r, q, hqh, w,
              ceiling, theta_index, unseen, variant, first, theta_scale, gamma_scale, theta_var_scale,
              o_theta, o_gamma, o_svar, o_nis, o_fading, o_pvar, keep_pvar, failed, resets):
    """n steps for one tile.  A (n, 9, 9) and G (n, 9, 30): the blocks of Φ_y (module
    docstring; G's columns are the y states it multiplies, G₁ in 18-23 and G₂ in 24-29).
    The nonzero columns of row i (unions over the chunk, unsigned) are
    ``pat_col[q, pat_ptr[p, i]:pat_ptr[p, i + 1]]``: p = 0 for A, whose columns are listed
    as the rows of P_d (q = 0) and of P_s (q = 1, the same + 9); p = 1, q = 2 for G₁;
    p = 2, q = 3 for G₂.  z (B, n, m): the observations of the whole batch, of which the tile's lanes are
    rows ``rows`` (L,); x (30, L); P (30, 30, L); V (m, L), updated in place; outputs,
    trajectory first (the layout the caller stores) and in float64 SI, each of the filter's
    values times its scale (theta_scale (12,), gamma_scale (m,), theta_var_scale (12,)):
    o_theta (L, n, 12), o_gamma (L, n, m), o_svar (L, n, m) (S's diagonal, gamma_scale²),
    o_nis (L, n) (γᵀ S⁻¹ γ = νᵀν, unitless), o_fading (L, n), o_pvar (L, n, 12); ``failed``
    and ``resets`` (L,) count per lane."""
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
    sdiag = np.empty((m, L), dt)
    lam = np.empty(L, dt)
    mdiag = np.empty((m, L), dt)
    scale = np.empty((30, L), dt)
    Pm2 = Pm.reshape((30, 30 * L))
    HP2 = HP.reshape((m, 30 * L))
    first_step = first
    for s in range(n):
        a_s, g_s = A[s], G[s]
        # x⁻ = Φ x (the bias states are constant): d⁻ = A d + g₁ − g₂, s⁻ = A s + g₁ + g₂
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
        _innovation(z, rows, s, xm, h_ia, h_ib, h_va, h_vb, gamma)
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
            faded = _fading_factor(gamma, mdiag, V, first_step, rho, beta, one, zero, w, hqh, r, lam)
        # P⁻ = λ Φ P Φᵀ (Q is added below); most steps have λ = 1 in every lane, and
        # multiplying by 1 is exact, so those skip the pass
        if faded:
            lv = lanes.load0(lam)
            for i in range(30):
                for j in range(30):
                    lanes.store(Pm, i, j, lanes.mul(lanes.load(Pm, i, j), lv))
            _keep_unseen_sums(Pm, unseen, lam, one, True)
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


@kernel(parallel=True, nogil=True)
def _run_tiles(A, G, pat_ptr, pat_col, z, x, P, V, scalars, h_ia, h_ib, h_va, h_vb, r, q, hqh, w,
              ceiling, theta_index, unseen, variant, first, theta_scale, gamma_scale, theta_var_scale,
              o_theta, o_gamma, o_svar, o_nis, o_fading, o_pvar, keep_pvar, failed, resets):
    """All tiles of the batch, in parallel.  Leading dimension of x, P, V, ``failed`` and
    ``resets``: the tile; of z (B, n, m) and of the outputs: the trajectory (the outputs
    tiles · L, padding included; a padding lane reads the last trajectory's z, as its state
    is a copy of that trajectory's)."""
    L = LANES
    for t in prange(x.shape[0]):
        lo, hi = t * L, (t + 1) * L
        _run_tile(A, G, pat_ptr, pat_col, z, lanes.tile_rows(t, z.shape[0]), x[t], P[t], V[t], scalars, h_ia, h_ib, h_va, h_vb, r, q, hqh,
                  w, ceiling, theta_index, unseen, variant, first, theta_scale, gamma_scale, theta_var_scale,
                  o_theta[lo:hi], o_gamma[lo:hi], o_svar[lo:hi], o_nis[lo:hi], o_fading[lo:hi],
                  o_pvar[lo:hi], keep_pvar,
                  failed[t], resets[t])


def run_tiles(tr: Transition, model: FilterModel, z, state: FilterState, first: bool,
              out: FilterOutputs):
    """One chunk of n steps for all tiles of the batch, in parallel.

    Parameters
    ----------
    tr : :class:`Transition` of the chunk; model : :class:`FilterModel`
    z : (B, n, m) the scaled observations, trajectory first (a padding lane reads the last
        trajectory's, as its state is a copy of that trajectory's)
    state : :class:`FilterState`, advanced in place
    first : whether this is the filter's first step (V starts from γγᵀ)
    out : :class:`FilterOutputs`, written

    The named tuples are unpacked here, in Python (see :func:`drinsgen.kernels.truth.
    truth_chunk`: Numba's parallel loops lost writes through tuples)."""
    scalars = np.array([model.forgetting, model.weakening, model.one, model.zero],
                       dtype=type(model.one))
    _run_tiles(tr.A, tr.G, tr.pat_ptr, tr.pat_col, z, state.x, state.P, state.V, scalars,
               model.h_ia, model.h_ib, model.h_va, model.h_vb, model.r, model.q, model.hqh,
               model.w, model.ceiling, model.theta_index, model.unseen, model.variant, first,
               model.theta_scale, model.gamma_scale, model.theta_var_scale, out.theta,
               out.gamma, out.svar, out.nis, out.fading, out.pvar, out.keep_pvar, out.failed, out.resets)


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


# --------------------------------------------------------------------------- square-root form


class SqrtTransition(NamedTuple):
    """One chunk's Φ_y for the square-root kernel (:meth:`StrongTrackingFilter._sqrt_blocks`):
    ``F`` (n, 18, 30) its navigation rows (the bias rows are the identity), the nonzero
    columns of each row, ascending (unions over the chunk), ``f_col[f_ptr[i]:f_ptr[i + 1]]``,
    where those up to column c end (``f_end`` (18, 30): row i's sum for (Φ U)_ic, U being
    upper triangular, is over ``f_col[f_ptr[i]:f_end[i, c]]``), and the Householder sweep's lists (:func:`householder_lists`): for row i the columns it
    folds into its diagonal, ``hh_col[hh_ptr[i]:hh_ptr[i + 1]]`` (i first; column 30 + k is
    the Q^½ column of state k), and the rows above it that the reflection reaches,
    ``hr_row[hr_ptr[i]:hr_ptr[i + 1]]``; all indices unsigned."""

    F: np.ndarray
    f_ptr: np.ndarray
    f_col: np.ndarray
    f_end: np.ndarray
    hh_ptr: np.ndarray
    hh_col: np.ndarray
    hr_ptr: np.ndarray
    hr_row: np.ndarray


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
def _run_tile_sqrt(F, f_ptr, f_col, f_end, hh_ptr, hh_col, hr_ptr, hr_row, q_cols, q_sqrt, z, rows,
                   x, U, V, scalars, h_ia, h_ib, h_va, h_vb, r, hqh, w, ceiling, theta_index,
                   unseen, variant, first, theta_scale, gamma_scale, theta_var_scale, o_theta, o_gamma,
                   o_svar, o_nis, o_fading, o_pvar, keep_pvar):
    """n steps of the square-root form for one tile: U (30, 30, L) upper triangular with
    P = U Uᵀ, advanced in place with x (30, L) and V (m, L); the other arguments as
    :func:`_run_tile`'s, Φ_y given as :class:`SqrtTransition`'s arrays, ``q_cols`` the
    states Q drives and ``q_sqrt`` (30,) Q^½'s diagonal.

    Time update: W = [√λ Φ U, Q^½] is made upper triangular by Householder reflections
    from the right, row by row from the bottom (the lists say which columns each row folds
    in and which rows above it reaches), W Θ = [U⁻, 0].  Measurement update: the nine
    observations one at a time (R is diagonal), each by Carlson's triangular square-root
    update (Carlson 1973; Grewal & Andrews, *Kalman Filtering*, § 6.5), which keeps U
    upper triangular; the sequential innovations δ_r and their variances α_r give
    γᵀ S⁻¹ γ = Σ δ_r² / α_r."""
    L = LANES
    n, m = z.shape[1], z.shape[2]
    dt = U.dtype
    rho, beta, one, zero = scalars[0], scalars[1], scalars[2], scalars[3]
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
        _innovation(z, rows, s, xm, h_ia, h_ib, h_va, h_vb, gamma)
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
            faded = _fading_factor(gamma, mdiag, V, first_step, rho, beta, one, zero, w, hqh, r, lam)
        if faded:  # √λ Φ U (eq. 13); λ = 1 is exact and skips the pass
            sl = lanes.sqrt(lanes.load0(lam))
            for i in range(30):
                for c in range(30):
                    lanes.store(W, i, c, lanes.mul(lanes.load(W, i, c), sl))
            _keep_unseen_sums(W, unseen, lam, one, False)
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
def _run_tiles_sqrt(F, f_ptr, f_col, f_end, hh_ptr, hh_col, hr_ptr, hr_row, q_cols, q_sqrt, z, x, U, V,
                    scalars, h_ia, h_ib, h_va, h_vb, r, hqh, w, ceiling, theta_index, unseen,
                    variant, first, theta_scale, gamma_scale, theta_var_scale, o_theta, o_gamma, o_svar,
                    o_nis, o_fading, o_pvar, keep_pvar):
    """All tiles of the batch in parallel (as :func:`_run_tiles`), square-root form."""
    L = LANES
    for t in prange(x.shape[0]):
        lo, hi = t * L, (t + 1) * L
        _run_tile_sqrt(F, f_ptr, f_col, f_end, hh_ptr, hh_col, hr_ptr, hr_row, q_cols, q_sqrt, z,
                       lanes.tile_rows(t, z.shape[0]), x[t], U[t], V[t], scalars, h_ia, h_ib,
                       h_va, h_vb, r, hqh, w, ceiling, theta_index, unseen, variant, first, theta_scale,
                       gamma_scale, theta_var_scale, o_theta[lo:hi], o_gamma[lo:hi],
                       o_svar[lo:hi], o_nis[lo:hi], o_fading[lo:hi], o_pvar[lo:hi], keep_pvar)


def run_tiles_sqrt(tr: SqrtTransition, model: FilterModel, q_cols, q_sqrt, z, state: FilterState,
                   first: bool, out: FilterOutputs):
    """One chunk of the square-root form for all tiles (``state.P`` holds U's tiles); the
    arguments as :func:`run_tiles`'s, with ``q_cols`` (unsigned) the states Q drives and
    ``q_sqrt`` (30,) Q^½'s diagonal in the filter's dtype."""
    scalars = np.array([model.forgetting, model.weakening, model.one, model.zero],
                       dtype=type(model.one))
    _run_tiles_sqrt(tr.F, tr.f_ptr, tr.f_col, tr.f_end, tr.hh_ptr, tr.hh_col, tr.hr_ptr, tr.hr_row, q_cols,
                    q_sqrt, z, state.x, state.P, state.V, scalars, model.h_ia, model.h_ib,
                    model.h_va, model.h_vb, model.r, model.hqh, model.w, model.ceiling,
                    model.theta_index, model.unseen, model.variant, first, model.theta_scale,
                    model.gamma_scale, model.theta_var_scale, out.theta, out.gamma, out.svar,
                    out.nis, out.fading, out.pvar, out.keep_pvar)


#: ``LANES`` is the tile width its callers pad a batch to (:mod:`.lanes`'s)
__all__ = ["LANES", "VARIANT_CODES", "Transition", "FilterModel", "FilterState", "FilterOutputs",
           "run_tiles", "to_tiles", "from_tiles", "SqrtTransition", "householder_lists",
           "run_tiles_sqrt"]
