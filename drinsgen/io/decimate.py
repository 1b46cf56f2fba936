"""From per-step series to stored samples: the value at each interval's end, or its mean.

Stored sample j (j = 0, 1, …) covers filter steps k = j·w + 1 … (j+1)·w (the samples at
t_k = k·dt) and is stamped t = (j+1)·w·dt.  ``sample`` keeps the value at that last step
(an instantaneous sample, as a 60 s log of a 1 Hz filter would); ``mean`` keeps the mean
over the w steps, so that a detector on stored data sees every step's information (a burst
of large innovations between two samples is not lost).  The mean is summed step by step
in float64, in the same order whatever the batch or chunk: the pipeline's chunks begin
and end on interval boundaries in this mode (:func:`chunk_multiple`), so an interval never
straddles two chunks and every dataset is the same bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
import torch

REDUCTIONS = ("sample", "mean")


def chunk_multiple(strides, reductions) -> int:
    """The number of steps every chunk must be a multiple of: the least common multiple of
    the strides stored as interval means (1 if none is).

    Parameters
    ----------
    strides : sequence of int
        Filter steps per stored sample of each stream.
    reductions : str or sequence of str
        Each stream's reduction (one name: all of them).
    """
    if isinstance(reductions, str):
        reductions = [reductions] * len(strides)
    means = [w for w, r in zip(strides, reductions) if r == "mean"]
    return math.lcm(*means) if means else 1


class Decimator:
    """Picks or averages the stored samples of a stream of chunks.

    Parameters
    ----------
    stride : int
        w, filter steps per stored sample.
    reduce : {"sample", "mean"}
        See the module docstring.
    n_stored : int
        Stored samples in the run (the last, incomplete interval of a run is not stored).
    """

    def __init__(self, stride: int, reduce: str, n_stored: int):
        if reduce not in REDUCTIONS:
            raise ValueError(f"store.reduce: {reduce!r}; allowed: {', '.join(REDUCTIONS)}")
        self.w, self.reduce, self.n_stored = stride, reduce, n_stored

    def select(self, k0: int, n: int) -> tuple[int, np.ndarray]:
        """For a chunk of steps k0 … k0+n−1 (samples k0+1 … k0+n): the first stored sample it
        completes and the chunk positions of the samples kept (``sample`` mode)."""
        k = k0 + 1 + np.arange(n)
        keep = np.nonzero((k % self.w == 0) & (k // self.w <= self.n_stored))[0]
        return (int(k[keep[0]] // self.w) - 1 if len(keep) else 0), keep

    def __call__(self, k0: int, arrays: dict[str, torch.Tensor]):
        """Stored samples of one chunk: ``(s0, {name: (B, s, …)})``, or None if it completes none.

        Parameters
        ----------
        k0 : int
            The chunk's first step.
        arrays : dict of (B, n, …) tensors
            Per-step series of the chunk.
        """
        n = next(iter(arrays.values())).shape[1]
        if self.reduce == "sample" or self.w == 1:
            s0, keep = self.select(k0, n)
            if not len(keep):
                return None
            sel = torch.as_tensor(keep)
            return s0, {name: a[:, sel.to(a.device)] for name, a in arrays.items()}
        if k0 % self.w:
            raise ValueError(f"store.reduce=mean: a chunk starts at step {k0}, inside an "
                             f"interval of {self.w} steps")
        s0 = k0 // self.w
        s = min(n // self.w, self.n_stored - s0)
        if s <= 0:
            return None
        out = {}
        for name, a in arrays.items():
            a = a[:, :s * self.w].to(torch.float64).reshape((a.shape[0], s, self.w) + tuple(a.shape[2:]))
            acc = a[:, :, 0].clone()
            for j in range(1, self.w):  # step by step: one summation order, whatever the chunk
                acc += a[:, :, j]
            out[name] = acc / self.w
        return s0, out


__all__ = ["REDUCTIONS", "chunk_multiple", "Decimator"]
