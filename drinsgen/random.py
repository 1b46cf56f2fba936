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

    ``next(n_steps, n_channels)`` returns a float64 array ``(B, n_steps, n_channels)``: the
    same buffer every time its shape repeats, so the next call overwrites it (a fresh array
    of tens of MB per chunk makes the filling threads wait on its first-touch page faults:
    up to 2× slower in a microbenchmark, 360 trajectories × 300 steps).
    """

    def __init__(self, seed: int, indices, namespace: int = DATASET):
        self._gens = [generator(seed, i, "noise", namespace) for i in indices]
        self._buffer = None

    def next(self, n_steps: int, n_channels: int) -> np.ndarray:
        shape = (len(self._gens), n_steps, n_channels)
        if self._buffer is None or self._buffer.shape != shape:
            self._buffer = np.empty(shape)
        out = self._buffer

        def fill(lo, hi):
            for b in range(lo, hi):
                self._gens[b].standard_normal(out=out[b])

        # numpy releases the GIL while it fills an array: split the batch over threads (each
        # trajectory still draws from its own generator, so the numbers do not change)
        workers = max(1, min(torch.get_num_threads(), len(self._gens) // 64))
        if workers == 1:
            fill(0, len(self._gens))
        else:
            edges = np.linspace(0, len(self._gens), workers + 1).astype(int)
            list(_fill_pool(workers, os.getpid()).map(fill, edges[:-1], edges[1:]))
        return out
