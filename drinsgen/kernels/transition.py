"""Compiled CPU kernel of the nominal model's transition matrices
(:func:`drinsgen.model.error_model.system_transition` and
:func:`~drinsgen.model.error_model.joint_transition`): Φ_k of every step of a chunk from its
navigation matrix A and the two systems' step-mean C_s^n.

The eager reference forms Φ in about thirty PyTorch calls per system on (n, 9, 9), (n, 9, 6),
(n, 15, 15) and (n, 30, 30) arrays (each product as nine elementwise multiplications and
eight additions, :func:`drinsgen.model.batched.matmul`), so its cost is the calls' and the
temporaries'; here each step is formed in one pass, the
steps in parallel.  The operations are the reference's in its order (A dt; the products as
sums over the inner index q = 0, 1, … in turn, every term included, the zero ones too, so
that the signs of zero agree; I + A dt, then the half product added; B̄ dt, then (dt/2) A B̄
added), each rounded once, no fused multiply-adds: the numbers are its bits.  The two systems
share A, so their Φ_AA (the reference forms it twice) is formed once.
"""

from __future__ import annotations

from numba import prange

from .compiler import kernel  # first: the code generator's settings


@kernel(parallel=True)
def form_transitions(a, c_mean, dt, phi):
    """Φ_k = blkdiag(Φ_1, Φ_2) for every step k of a chunk, in place.

    Per system s with C̄ = C̄_s^n and B̄ = [[−C̄], [C̄], [0]] (9 × 6):
    Φ_AA = (I + A dt) + ½ (A dt)(A dt),  Φ_AB = B̄ dt + (dt/2) (A dt) B̄,
    Φ_BB = I₆, Φ_BA = 0: Φ = I + F̄ dt + F̄² dt²/2 with F̄ = [[A, B̄], [0, 0]], the
    second-order discretisation of the error model (:mod:`drinsgen.model.error_model`).

    Parameters
    ----------
    a : (n, 9, 9) float64
        The navigation matrix A at each step's middle (1/s and its ratios of units).
    c_mean : (2, n, 3, 3) float64
        Each system's C_s^n averaged over each step.
    dt : float
        Step length (s).
    phi : (n, 30, 30) float64
        Out: Φ_k, SI, in the joint 30-state order; every element written.
    """
    n = a.shape[0]
    half_dt = 0.5 * dt
    for k in prange(n):
        p = phi[k]
        for i in range(30):
            for j in range(30):
                p[i, j] = 0.0
        a_dt = a[k] * dt
        # Φ_AA: the two systems share A, so the reference's two Φ_AA have the same bits
        for i in range(9):
            for j in range(9):
                m = a_dt[i, 0] * a_dt[0, j]
                for q in range(1, 9):
                    m = m + a_dt[i, q] * a_dt[q, j]
                eye = 1.0 if i == j else 0.0
                v = (eye + a_dt[i, j]) + 0.5 * m
                p[i, j] = v
                p[15 + i, 15 + j] = v
        for s in range(2):
            o = 15 * s
            c = c_mean[s, k]
            for i in range(9):
                # (A dt) B̄ over q in order; B̄'s +0 rows are products too (their −0s count)
                for j in range(3):  # B̄'s column j: −C̄ in rows 0-2
                    m = a_dt[i, 0] * -c[0, j]
                    m = m + a_dt[i, 1] * -c[1, j]
                    m = m + a_dt[i, 2] * -c[2, j]
                    for q in range(3, 9):
                        m = m + a_dt[i, q] * 0.0
                    b = -c[i, j] if i < 3 else 0.0
                    p[o + i, o + 9 + j] = b * dt + half_dt * m
                for j in range(3):  # B̄'s column 3 + j: C̄ in rows 3-5
                    m = a_dt[i, 0] * 0.0
                    for q in range(1, 3):
                        m = m + a_dt[i, q] * 0.0
                    for q in range(3, 6):
                        m = m + a_dt[i, q] * c[q - 3, j]
                    for q in range(6, 9):
                        m = m + a_dt[i, q] * 0.0
                    b = c[i - 3, j] if 3 <= i < 6 else 0.0
                    p[o + i, o + 12 + j] = b * dt + half_dt * m
            for i in range(6):
                p[o + 9 + i, o + 9 + i] = 1.0


__all__ = ["form_transitions"]
