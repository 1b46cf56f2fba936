"""Per-trajectory random streams.

Every random number of trajectory ``i`` comes from generators seeded by
``SeedSequence(seed, spawn_key=(namespace, i, stream))``, so trajectory ``i`` is
bit-identical whether it is simulated alone, in a batch of thousands or in another shard.
Streams are independent of each other: drawing more scenario numbers never shifts the
noise.  The per-step noise stream is consumed in (step, channel) order, chunk after chunk,
so the chunk length does not change the numbers either.
"""

from __future__ import annotations

import functools
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

STREAMS = {"scenario": 0, "imu": 1, "initial": 2, "noise": 3}
DATASET, CALIBRATION = 0, 1  # namespaces: the dataset's trajectories, the Λ calibration run


def trajectory_seed(seed: int, index: int, namespace: int = DATASET) -> int:
    """A 63-bit integer that identifies trajectory ``index`` (stored as a label)."""
    ss = np.random.SeedSequence(seed, spawn_key=(namespace, int(index)))
    return int(ss.generate_state(2, np.uint32).view(np.uint64)[0] >> np.uint64(1))


def generator(seed: int, index: int, stream: str, namespace: int = DATASET) -> np.random.Generator:
    ss = np.random.SeedSequence(seed, spawn_key=(namespace, int(index), STREAMS[stream]))
    return np.random.Generator(np.random.Philox(ss))


@functools.lru_cache(maxsize=4)
def _fill_pool(workers: int, pid: int) -> ThreadPoolExecutor:
    """One pool per worker count for the whole process (starting threads for every chunk
    cost ≈ 2 ms a chunk); keyed by the process id too, because a forked child inherits the
    pool but not its threads."""
    return ThreadPoolExecutor(workers, thread_name_prefix="drinsgen-noise")


class NoiseStreams:
    """Standard-normal white noise for a batch of trajectories, chunk by chunk.

    ``next(n_steps, n_channels)`` returns a float64 array ``(B, n_steps, n_channels)``, one of
    two buffers kept per shape, so the call after next overwrites it (a fresh array of tens
    of MB per chunk makes the filling threads wait on its first-touch page faults: up to 2×
    slower in a microbenchmark, 360 trajectories × 300 steps).

    ``prefetch(n_steps, n_channels)`` starts drawing the next block in background threads
    (into the other buffer) and returns at once, so the draws overlap whatever the caller
    does meanwhile; ``next`` then waits for them.  A prefetched block is consumed like any
    other draws: a ``next`` of another length takes its first steps and keeps the rest for
    the calls after it, so prefetching never changes the numbers.
    """

    def __init__(self, seed: int, indices, namespace: int = DATASET):
        self._gens = [generator(seed, i, "noise", namespace) for i in indices]
        self._buffers = {}  # shape -> [two arrays]
        self._last = None  # the array the last ``next`` returned (the caller may still read it)
        self._carry = None  # drawn steps not yet returned, (B, p, n_channels)
        self._pending = []  # futures still filling ``_carry``

    def _buffer(self, shape) -> np.ndarray:
        pair = self._buffers.get(shape)
        if pair is None:
            pair = self._buffers[shape] = [np.empty(shape), np.empty(shape)]
        return pair[1] if pair[0] is self._last else pair[0]

    def _fill(self, out: np.ndarray, first_step: int, wait: bool):
        """Draw steps ``first_step:`` of ``out`` (B, n, c), each trajectory from its own
        generator; returns the futures (none once done, if ``wait``)."""
        def fill(lo, hi):
            for b in range(lo, hi):
                self._gens[b].standard_normal(out=out[b, first_step:])

        # numpy releases the GIL while it fills an array: split the batch over threads (each
        # trajectory still draws from its own generator, so the numbers do not change)
        workers = max(1, min(torch.get_num_threads(), len(self._gens) // 64))
        edges = np.linspace(0, len(self._gens), workers + 1).astype(int)
        if wait and workers == 1:
            fill(0, len(self._gens))
            return []
        pool = _fill_pool(workers, os.getpid())
        futures = [pool.submit(fill, lo, hi) for lo, hi in zip(edges[:-1], edges[1:])]
        if wait:
            for f in futures:
                f.result()
            return []
        return futures

    def _settle(self):
        for f in self._pending:
            f.result()
        self._pending = []

    def next(self, n_steps: int, n_channels: int) -> np.ndarray:
        shape = (len(self._gens), n_steps, n_channels)
        self._settle()
        carry, self._carry = self._carry, None
        if carry is not None and carry.shape == shape:
            self._last = carry
            return carry
        out = self._buffer(shape)
        have = 0
        if carry is not None:
            if carry.shape[2] != n_channels:
                raise ValueError(f"noise: {n_channels} channels asked, {carry.shape[2]} drawn")
            have = min(n_steps, carry.shape[1])
            out[:, :have] = carry[:, :have]
            if have < carry.shape[1]:
                self._carry = carry[:, have:].copy()
        if have < n_steps:
            self._fill(out, have, wait=True)
        self._last = out
        return out

    def prefetch(self, n_steps: int, n_channels: int):
        """Start drawing the next ``n_steps`` steps in the background (nothing if drawn
        steps are still waiting)."""
        self._settle()
        if self._carry is not None or n_steps <= 0:
            return
        out = self._buffer((len(self._gens), n_steps, n_channels))
        self._carry = out
        self._pending = self._fill(out, 0, wait=False)
