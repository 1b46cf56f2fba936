"""Small batched linear algebra with the same bits for every trajectory, whatever the batch
and whatever the CPU.

A product ``a @ b`` of PyTorch tensors on the CPU goes to MKL (or to ATen's own kernels for
some shapes), which picks its code path by the processor, by the batch size (a plain
``v @ m.T`` with v (B, k) is one GEMM whose kernel BLAS picks by B) and by where each
matrix lies in memory: the same 3 × 3 or 9 × 9 product rounds differently on an AVX-512
Intel and an AVX2 AMD processor, and between the batches [13] and [13, 0] (torch 2.13.0 on
an AMD EPYC; ``MKL_CBWR`` changes those bits but did not reproduce the other machine's).
The model's matrices (the attitude and rotation chains, the error model's blocks, Φ, the
filter's Q and P0 in its own basis) feed every dataset, which must be the same bit for bit
on any machine and in any shard, so they are multiplied here: as a sum over the inner index
in its natural order, one rounding per product and per sum (IEEE 754 multiplication and
addition, elementwise, which every vector width computes alike).  The matrices are small
(3 × 3 to 30 × 30): the k elementwise passes cost less than the calls they replace.
"""

from __future__ import annotations

import torch


def matmul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """a @ b, the sum over k in order: the same bits on every CPU and in any batch.

    Parameters
    ----------
    a : (…, n, k)
        The left factor.
    b : (…, k, m)
        The right factor; batch dimensions broadcast as by ``@``.

    Returns
    -------
    (…, n, m): Σ_k a[…, :, k] b[…, k, :], added for k = 0, 1, … in turn.
    """
    if a.shape[-1] != b.shape[-2]:
        raise ValueError(f"matmul: inner dimensions {a.shape[-1]} and {b.shape[-2]} differ")
    out = a[..., :, 0:1] * b[..., 0:1, :]
    for k in range(1, a.shape[-1]):
        out = out + a[..., :, k:k + 1] * b[..., k:k + 1, :]
    return out


def matvec(m: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """``m @ v`` per row, as :func:`matmul`: the sum over k in order.

    Parameters
    ----------
    m : (n, k), or broadcastable to ``v.shape[:-1] + (n, k)``
        The matrices.
    v : (…, k)
        The vectors.

    Returns
    -------
    (…, n): Σ_k m[…, :, k] v[…, k].
    """
    return matmul(m, v.unsqueeze(-1)).squeeze(-1)


def rowdot(v: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Σ_i w_i v[..., i] for every row of v, added for i = 0, 1, … in turn (a plain
    ``.sum(-1)`` reduces a single row in a different order than many rows).

    Parameters
    ----------
    v : (…, k)
        The rows.
    w : (k,)
        The weights.

    Returns
    -------
    (…): Σ_i w_i v[…, i].
    """
    return matvec(w.reshape(1, -1), v).squeeze(-1)


__all__ = ["matmul", "matvec", "rowdot"]
