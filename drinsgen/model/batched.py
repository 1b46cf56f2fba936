"""Batched small linear algebra that gives every trajectory the same bits whatever the batch.

A plain ``v @ m.T`` with v of shape (B, k) is one GEMM whose kernel, and so its rounding,
BLAS picks by B: trajectory i would then differ in the last bits between a batch of 1 and
a batch of 1000.  Here every row gets its own small product (a batched GEMV through
``torch.bmm``), which BLAS computes the same way for any batch size.
"""

from __future__ import annotations

import math

import torch


def matvec(m: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """``m @ v`` per row: m (n, k) or broadcastable to ``v.shape[:-1] + (n, k)``, v (…, k)."""
    lead = v.shape[:-1]
    rows = math.prod(lead)
    n, k = m.shape[-2], m.shape[-1]
    # the row-vector form (1 × k)(k × n) per row: for one row as for many, BLAS runs the
    # same small-GEMM kernel (the column form m v would switch to GEMV for a single row)
    mt = m.transpose(-1, -2).expand(*lead, k, n).reshape(rows, k, n)
    return torch.bmm(v.reshape(rows, 1, k), mt).reshape(*lead, n)


def rowdot(v: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Σ_i w_i v[..., i] for every row of v (a plain ``.sum(-1)`` reduces a single row in a
    different order than many rows)."""
    return matvec(w.reshape(1, -1), v).squeeze(-1)
