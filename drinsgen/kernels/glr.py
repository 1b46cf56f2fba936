"""Compiled CPU kernels of the GLR jump test (:mod:`drinsgen.estimation.glr`): the plain
Kalman filter's gains of a chunk, the bank's responses, and its sums per trajectory.

The eager bank loops over the steps in Python, a dozen PyTorch calls a step on arrays of a
few thousand numbers; these kernels run a chunk at a time.  The work splits as the math
does (Willsky & Jones 1976; the notation of :mod:`drinsgen.estimation.glr`):

* :func:`kalman_gains`: P⁻ = Φ P Φᵀ + Q, S = H P⁻ Hᵀ + R = L Lᵀ, K = P⁻ Hᵀ S⁻¹ (two
  triangular solves), P = P⁻ − K H P⁻, the ceiling and the symmetrisation, step after
  step (the recursion is serial);
* :func:`responses`: every live onset slot's response e⁻_k = Φ_k e_{k−1} (e⁻_θ = f at its
  onset), the whitened signature ḡ = L_k⁻¹ H e⁻_k, its information C += ḡᵀ ḡ and
  e_k = e⁻_k − K_k H e⁻_k, for every step of the chunk, the M slots' p directions side by
  side as the M·p columns of one matrix; shared by the batch (the gains do not depend on
  the data);
* :func:`sums`: for each trajectory, in parallel, γ̄ = L_k⁻¹ γ_k, d += ḡᵀ γ̄ for every slot
  and direction, and the maximum of d²/C with its direction, onset and size ν̂ = d/C.

Φ is sparse (five to eight nonzero columns a row) and H more so: the products skip their
zeros, and every inner loop runs along the M·p contiguous columns (no BLAS: the order of
every sum is fixed, so the numbers do not depend on the CPU's vector width).  They are the
eager bank's to rounding (the sums run in another order); the tests hold them to 1e-9.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .compiler import helper, kernel  # first: the code generator's settings


@helper()
def _sparse_times(A, X, out):
    """out = A X, A's zeros skipped, each row of out built along X's contiguous rows."""
    for a in range(A.shape[0]):
        row = out[a]
        for q in range(X.shape[1]):
            row[q] = 0.0
        for b in range(A.shape[1]):
            v = A[a, b]
            if v != 0.0:
                src = X[b]
                for q in range(X.shape[1]):
                    row[q] += v * src[q]


@kernel(parallel=False)
def kalman_gains(phi, P, q, h, r, ceiling, gains, chol):
    """The plain Kalman filter's covariance recursion over a chunk, in place.

    Parameters
    ----------
    phi : (n, s, s) float64
        Φ_k in the filter's basis.
    P : (s, s) float64
        P of the step before the chunk; P of its last step on return.
    q, h : (s, s), (m, s) float64
        Q and H.
    r : (m,) float64
        R's diagonal.
    ceiling : (s,) float64
        The filter's variance ceiling (P's diagonal is scaled down to it by congruence).
    gains, chol : (n, s, m), (n, m, m) float64
        Out: K_k and the lower Cholesky factor L_k of S_k.

    Returns
    -------
    int: 0, or 1 + the step at which S lost positive definiteness.
    """
    n, s = phi.shape[0], phi.shape[1]
    m = h.shape[0]
    A = np.empty((s, s))
    Pp = np.empty((s, s))
    pht = np.empty((s, m))
    S = np.empty((m, m))
    Y = np.empty((m, s))
    scale = np.empty(s)
    for j in range(n):
        F = phi[j]
        # A = Φ P
        _sparse_times(F, P, A)
        # P⁻ = A Φᵀ + Q
        for a in range(s):
            for b in range(s):
                acc = 0.0
                for c in range(s):
                    f = F[b, c]
                    if f != 0.0:
                        acc += A[a, c] * f
                Pp[a, b] = acc + q[a, b]
        # P⁻ Hᵀ, and S = H P⁻ Hᵀ + R
        for a in range(s):
            for i in range(m):
                acc = 0.0
                for c in range(s):
                    acc += Pp[a, c] * h[i, c]
                pht[a, i] = acc
        _sparse_times(h, pht, S)
        for i in range(m):
            S[i, i] += r[i]
        # S = L Lᵀ
        L = chol[j]
        for i in range(m):
            for k in range(i + 1):
                acc = S[i, k]
                for c in range(k):
                    acc -= L[i, c] * L[k, c]
                if i == k:
                    if not acc > 0.0:
                        return j + 1
                    L[i, i] = np.sqrt(acc)
                else:
                    L[i, k] = acc / L[k, k]
            for k in range(i + 1, m):
                L[i, k] = 0.0
        # K = P⁻ Hᵀ S⁻¹: L Y = (P⁻ Hᵀ)ᵀ, then Lᵀ Kᵀ = Y
        for i in range(m):
            for a in range(s):
                acc = pht[a, i]
                for c in range(i):
                    acc -= L[i, c] * Y[c, a]
                Y[i, a] = acc / L[i, i]
        K = gains[j]
        for i in range(m - 1, -1, -1):
            for a in range(s):
                acc = Y[i, a]
                for c in range(i + 1, m):
                    acc -= L[c, i] * K[a, c]
                K[a, i] = acc / L[i, i]
        # P = P⁻ − K (P⁻ Hᵀ)ᵀ
        for a in range(s):
            for b in range(s):
                acc = 0.0
                for i in range(m):
                    acc += K[a, i] * pht[b, i]
                P[a, b] = Pp[a, b] - acc
        # the ceiling, by congruence, then P = (P + Pᵀ)/2
        over = False
        for a in range(s):
            scale[a] = 1.0
            if P[a, a] > ceiling[a]:
                scale[a] = np.sqrt(min(ceiling[a] / P[a, a], 1.0))
                over = True
        if over:
            for a in range(s):
                for b in range(s):
                    P[a, b] = P[a, b] * scale[a] * scale[b]
        for a in range(s):
            for b in range(a):
                v = 0.5 * (P[a, b] + P[b, a])
                P[a, b] = v
                P[b, a] = v
    return 0


@kernel(parallel=False)
def responses(phi, h, gains, chol, f, k0, every, tiny, e, c, gbar, weight, informed):
    """Every slot's response through a chunk, all slots at once as the columns of one
    matrix (so each product runs along M·p contiguous numbers).

    Parameters
    ----------
    phi : (n, s, s) float64
        Φ_k.
    h : (m, s) float64
        H.
    gains, chol : (n, s, m), (n, m, m) float64
        K_k and L_k.
    f : (s, p) float64
        The p jump directions.
    k0 : int
        The bank's step count at the chunk's first step.
    every : int
        A slot starts at every step k with k % every == 0, slot (k // every) % M.
    tiny : float
        A hypothesis with C at or below it has no information yet.
    e : (s, M·p) float64
        The slots' responses e_{k0−1}, slot-major columns; e after the chunk on return.
    c : (M·p,) float64
        Their information C; after the chunk on return.
    gbar : (n, m, M·p) float64
        Out: ḡ = L_k⁻¹ H e⁻_k of each step.
    weight : (n, M·p) float64
        Out: 1/C after each step, 0 for a hypothesis without information (it scores 0).
    informed : (n,) bool
        Out: some hypothesis has information at the step.
    """
    n, s = phi.shape[0], phi.shape[1]
    m = h.shape[0]
    p = f.shape[1]
    cols = c.shape[0]
    M = cols // p
    ep = np.empty((s, cols))
    g = np.empty((m, cols))
    for j in range(n):
        k = k0 + j
        # e⁻_k = Φ_k e_{k−1}
        _sparse_times(phi[j], e, ep)
        if k % every == 0:
            # a new hypothesis in its slot: e⁻_θ = f, no information yet
            q0 = ((k // every) % M) * p
            for a in range(s):
                for i in range(p):
                    ep[a, q0 + i] = f[a, i]
            for i in range(p):
                c[q0 + i] = 0.0
        # G = H e⁻_k
        _sparse_times(h, ep, g)
        # ḡ = L⁻¹ G (forward substitution, row by row),  C += ḡᵀ ḡ
        L = chol[j]
        out = gbar[j]
        for r in range(m):
            row = out[r]
            for q in range(cols):
                row[q] = g[r, q]
            for cc in range(r):
                v = L[r, cc]
                prev = out[cc]
                for q in range(cols):
                    row[q] -= v * prev[q]
            inv = 1.0 / L[r, r]
            for q in range(cols):
                row[q] *= inv
        for r in range(m):
            row = out[r]
            for q in range(cols):
                c[q] += row[q] * row[q]
        any_informed = False
        for q in range(cols):
            w = 0.0
            if c[q] > tiny:
                w = 1.0 / c[q]
                any_informed = True
            weight[j, q] = w
        informed[j] = any_informed
        # e_k = e⁻_k − K_k G
        K = gains[j]
        for a in range(s):
            dst = e[a]
            src = ep[a]
            for q in range(cols):
                dst[q] = src[q]
            for r in range(m):
                v = K[a, r]
                grow = g[r]
                for q in range(cols):
                    dst[q] -= v * grow[q]


@kernel(parallel=True)
def sums(gbar, weight, informed, chol, gamma, k0, every, p, start, d, statistic, direction, onset,
         size):
    """Every trajectory's sums d and the maximum of d²/C over the slots and directions, the
    trajectories in parallel.

    Parameters
    ----------
    gbar, weight, informed : (n, m, M·p), (n, M·p), (n,)
        :func:`responses`' ḡ, 1/C and whether any hypothesis is informed, each step.
    chol : (n, m, m) float64
        L_k.
    gamma : (B, n, m) float64
        The innovations γ_k.
    k0, every : int
        As :func:`responses`.
    p : int
        The directions per slot.
    start : (M,) int64
        Each slot's onset step before the chunk (−1: not started).
    d : (B, M·p) float64
        The sums before the chunk; after it on return.
    statistic, size : (B, n) float64
        Out: max d²/C and ν̂ = d/C of the maximum (the first of equal maxima in slot-major
        order).
    direction, onset : (B, n) int64
        Out: its direction and onset step (−1 where no hypothesis is informed).
    """
    B, n, m = gamma.shape
    cols = weight.shape[1]
    M = cols // p
    for b in prange(B):
        st = start.copy()
        wb = np.empty(m)
        val = np.empty(cols)
        bits = val.view(np.int64)
        db = d[b]
        for j in range(n):
            k = k0 + j
            if k % every == 0:
                slot = (k // every) % M
                st[slot] = k
                for i in range(p):
                    db[slot * p + i] = 0.0
            # γ̄ = L⁻¹ γ
            L = chol[j]
            for r in range(m):
                acc = gamma[b, j, r]
                for cc in range(r):
                    acc -= L[r, cc] * wb[cc]
                wb[r] = acc / L[r, r]
            # d += ḡᵀ γ̄
            gj = gbar[j]
            for r in range(m):
                v = wb[r]
                row = gj[r]
                for q in range(cols):
                    db[q] += v * row[q]
            # the maximum of l = d²/C (0 without information): l ≥ 0, so its bits as an
            # integer order as l does, and the integer maximum vectorises
            wj = weight[j]
            for q in range(cols):
                val[q] = db[q] * db[q] * wj[q]
            top = bits[0]
            for q in range(1, cols):
                top = max(top, bits[q])
            where = 0
            while bits[where] != top:
                where += 1
            statistic[b, j] = val[where]
            size[b, j] = db[where] * wj[where]
            if informed[j]:
                direction[b, j] = where % p
                onset[b, j] = st[where // p]
            else:
                direction[b, j] = -1
                onset[b, j] = -1


__all__ = ["kalman_gains", "responses", "sums"]
