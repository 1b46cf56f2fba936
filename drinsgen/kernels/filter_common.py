"""What both forms of the filter's compiled kernel share: the helpers they call (the
innovation, the fading factor of eq. 14, the unseen bias sums' share of it) and the cast of
the model's scalars to the filter's dtype.  The lanes, the tiles and the y basis these work
in are explained in :mod:`drinsgen.kernels.filter`; the kernels are in
:mod:`.filter_covariance` and :mod:`.filter_sqrt`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import lanes
from .compiler import helper  # first: the code generator's settings
from .lanes import LANES

N_NAV2 = 18  # navigation states of both systems (the y basis puts them first)
N_PAIRS = 9  # row pairs (i, i + 9) of U: a navigation difference and its common mode


@helper()
def innovation(z, rows, s, xm, h_ia, h_ib, h_va, h_vb, gamma):
    """γ = z − H x⁻ into gamma (m, L): z (B, n, m) the batch's observations, of which the
    tile's lanes are rows ``rows``, at step s; xm (30, L) the predicted state; H as two
    (index, value) pairs per row."""
    for rr in range(gamma.shape[0]):
        hx = lanes.fused_scaled_sum(h_va[rr], lanes.load1(xm, h_ia[rr]), h_vb[rr], lanes.load1(xm, h_ib[rr]))
        lanes.store1(gamma, rr, lanes.sub(lanes.load_rows(z, rows, s, rr), hx))


@helper()
def fading_factor(gamma, m_diag, V, first_step, rho, beta, one, zero, w, hqh, r, lam):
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
def keep_unseen_sums(M, unseen, lam, one, columns):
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


class SharedGain(NamedTuple):
    """A plain Kalman filter's gain, step by step, when every lane carries the same P.

    With no fading (variant ``kf``), P_k follows the Riccati recursion
    P⁻ = Φ P Φᵀ + Q, S = H P⁻ Hᵀ + R, P = P⁻ − P⁻Hᵀ S⁻¹ H P⁻, in which no observation
    appears; Φ_k, H, Q and R are the batch's (one nominal motion, one model), so from a
    common P₀ every trajectory has the same P_k, S_k and gain.  The covariance kernel then
    runs the recursion in one tile and records, per step s, what the others' state update
    needs: ``W`` (n, m, 30) = L⁻¹ H P⁻ (S = L Lᵀ), ``chol`` (n, m, m) L below its diagonal,
    ``inv_pivot`` (n, m) 1 / L_rr, ``sdiag`` (n, m) S's diagonal and ``pdiag`` (n, 12) the
    updated variances of θ's states, in the filter's dtype."""

    W: np.ndarray
    chol: np.ndarray
    inv_pivot: np.ndarray
    sdiag: np.ndarray
    pdiag: np.ndarray


def shared_gain(n: int, m: int, dtype) -> SharedGain:
    """An empty :class:`SharedGain` for a chunk of ``n`` steps and ``m`` observations."""
    return SharedGain(np.empty((n, m, 30), dtype), np.zeros((n, m, m), dtype),
                      np.empty((n, m), dtype), np.empty((n, m), dtype), np.empty((n, 12), dtype))


def in_dtype(model):
    """``model`` with ρ and β in the filter's dtype, as the kernels compute with them (a
    Python float would make Numba compute in float64, and change float32's bits).

    Parameters
    ----------
    model : :class:`~drinsgen.kernels.filter.FilterModel`; its ``one`` gives the dtype
    """
    dt = type(model.one)
    return model._replace(forgetting=dt(model.forgetting), weakening=dt(model.weakening))


__all__ = ["N_NAV2", "N_PAIRS", "innovation", "fading_factor", "keep_unseen_sums", "in_dtype",
           "SharedGain", "shared_gain"]
