"""Compiled CPU kernel of the nominal model's transition matrices
(:func:`drinsgen.model.error_model.system_transition` and
:func:`~drinsgen.model.error_model.joint_transition`): Φ_k of every step of a chunk from its
navigation matrix A and the two systems' step-mean C_s^n.

The eager reference forms Φ in about thirty PyTorch calls per system on (n, 9, 9) and
(n, 30, 30) arrays (the products as nine elementwise passes, :func:`drinsgen.model.batched.matmul`),
so its cost is the calls' and the temporaries'; here each step is formed in one pass, the
steps in parallel.  The operations are the reference's in its order (A dt; the products as
sums over the inner index k = 0, 1, … in turn, every term included, the zero ones too, so
that the signs of zero agree; I + A dt, then the half product added; B̄ dt, then (dt/2) A B̄
added), each rounded once, no fused multiply-adds: the numbers are its bits.
"""

from __future__ import annotations

from numba import prange

from .compiler import helper, kernel  # first: the code generator's settings


@helper()
def _b_bar(c, q, j):
    """Element (q, j) of B̄ = [[−C̄], [C̄], [0]] (9 × 6) for C̄ = ``c`` (3, 3): as the reference
    builds it, −C̄ (negated, −0 for +0) in rows 0-2 of columns 0-2, C̄ in rows 3-5 of columns
    3-5, +0 elsewhere."""
    if j < 3:
        return -c[q, j] if q < 3 else 0.0
    return c[q - 3, j - 3] if 3 <= q < 6 else 0.0


@kernel(parallel=True)
def joint_transitions(a, c_mean, dt, phi):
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
        ak = a[k]
        for s in range(2):
            o = 15 * s
            c = c_mean[s, k]
            for i in range(9):
                for j in range(9):
                    # (A dt)(A dt), the sum over q in order: A dt is formed again per term
                    m = (ak[i, 0] * dt) * (ak[0, j] * dt)
                    for q in range(1, 9):
                        m = m + (ak[i, q] * dt) * (ak[q, j] * dt)
                    eye = 1.0 if i == j else 0.0
                    p[o + i, o + j] = (eye + ak[i, j] * dt) + 0.5 * m
                for j in range(6):
                    m = (ak[i, 0] * dt) * _b_bar(c, 0, j)
                    for q in range(1, 9):
                        m = m + (ak[i, q] * dt) * _b_bar(c, q, j)
                    p[o + i, o + 9 + j] = _b_bar(c, i, j) * dt + half_dt * m
            for i in range(6):
                p[o + 9 + i, o + 9 + i] = 1.0


__all__ = ["joint_transitions"]
