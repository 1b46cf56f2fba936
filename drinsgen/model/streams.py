"""Per-trajectory random streams.

Every random number of trajectory ``i`` comes from streams seeded by
``SeedSequence(seed, spawn_key=(namespace, i, stream))``, so trajectory ``i`` is
bit-identical whether it is simulated alone, in a batch of thousands or in another shard.
Streams are independent of each other: drawing more scenario numbers never shifts the
noise.

The few draws per trajectory (scenario, IMU, initial errors) come from numpy ``Generator``
objects.  The per-step noise, 33 normals per step, is counter based
(:mod:`drinsgen.kernels.noise`): normal number j = step·channels + channel of trajectory
``i`` is a function of the trajectory's four key words and of j alone, consumed in (step,
channel) order, so the chunk length does not change the numbers either.
"""

from __future__ import annotations

import numpy as np

STREAMS = {"scenario": 0, "imu": 1, "initial": 2, "noise": 3,
           # the unmodelled error sources (drinsgen.truth.unmodelled): constants, per-step
           # noise, the flicker grid's noise, the schedules of intermittent faults
           "unmodelled": 4, "unmodelled_noise": 5, "flicker": 6, "fault_schedule": 7}
DATASET, CALIBRATION = 0, 1  # namespaces: the dataset's trajectories, the Λ calibration run


def trajectory_seed(seed: int, index: int, namespace: int = DATASET) -> int:
    """A 63-bit integer that identifies trajectory ``index`` (stored as a label): the first
    64 bits of ``SeedSequence(seed, spawn_key=(namespace, index))``'s state, shifted right
    by one.

    Parameters
    ----------
    seed : int
        The scenario's seed.
    index : int
        The trajectory's global index.
    namespace : int
        :data:`DATASET` or :data:`CALIBRATION`.

    Returns
    -------
    int in [0, 2⁶³).
    """
    ss = np.random.SeedSequence(seed, spawn_key=(namespace, int(index)))
    return int(ss.generate_state(2, np.uint32).view(np.uint64)[0] >> np.uint64(1))


def generator(seed: int, index: int, stream: str, namespace: int = DATASET) -> np.random.Generator:
    """Trajectory ``index``'s numpy generator for ``stream``: Philox seeded by
    ``SeedSequence(seed, spawn_key=(namespace, index, STREAMS[stream]))``.

    Parameters
    ----------
    seed : int
        The scenario's seed.
    index : int
        The trajectory's global index.
    stream : str
        A key of :data:`STREAMS` (``scenario``, ``imu``, ``initial``, …).
    namespace : int
        :data:`DATASET` or :data:`CALIBRATION`.

    Returns
    -------
    numpy.random.Generator
    """
    ss = np.random.SeedSequence(seed, spawn_key=(namespace, int(index), STREAMS[stream]))
    return np.random.Generator(np.random.Philox(ss))


def noise_key(seed: int, index: int, namespace: int = DATASET, stream: str = "noise") -> np.ndarray:
    """The four 32-bit words (k₀, k₁, s₀, s₁) of trajectory ``index``'s counter-based
    ``stream``: the Philox key and the two upper counter words (128 bits from its seed
    sequence).

    Parameters
    ----------
    seed : int
        The scenario's seed.
    index : int
        The trajectory's global index.
    namespace : int
        :data:`DATASET` or :data:`CALIBRATION`.
    stream : str
        A key of :data:`STREAMS` (``noise``, ``unmodelled_noise``, ``flicker``).

    Returns
    -------
    (4,) uint32
    """
    ss = np.random.SeedSequence(seed, spawn_key=(namespace, int(index), STREAMS[stream]))
    return ss.generate_state(4, np.uint32)


_PHILOX_M = (0xD2511F53, 0xCD9E8D57)
_PHILOX_W = (0x9E3779B9, 0xBB67AE85)


def philox4x32_10(counter, key) -> np.ndarray:
    """Philox4x32-10 (Salmon et al. 2011, Random123's reference) in numpy, for reference.
    The compiled noise kernel is tested against this and this against Random123's known
    answers.

    Parameters
    ----------
    counter : (…, 4) array_like of 32-bit words
        The counter (c₀ lowest).
    key : (…, 2) array_like of 32-bit words
        The key (broadcast against ``counter``).

    Returns
    -------
    (…, 4) uint32: ten rounds of Philox.
    """
    m = np.uint64(0xFFFFFFFF)
    c = [np.asarray(counter, dtype=np.uint64)[..., i] for i in range(4)]
    k = [np.asarray(key, dtype=np.uint64)[..., i] for i in range(2)]
    for _ in range(10):
        p0, p1 = np.uint64(_PHILOX_M[0]) * c[0], np.uint64(_PHILOX_M[1]) * c[2]
        c = [(p1 >> np.uint64(32)) ^ c[1] ^ k[0], p1 & m, (p0 >> np.uint64(32)) ^ c[3] ^ k[1], p0 & m]
        k = [(k[0] + np.uint64(_PHILOX_W[0])) & m, (k[1] + np.uint64(_PHILOX_W[1])) & m]
    return np.stack(c, -1).astype(np.uint32)


def standard_normals_reference(key, first: int, n: int) -> np.ndarray:
    """Normals ``first … first + n − 1`` of the streams with key words ``key``, from
    :func:`philox4x32_10` and the Box-Muller transform with numpy's ``log``, ``cos`` and
    ``sin`` (the compiled kernel writes these out; they agree to ≈ 10⁻¹⁴).  Counter p
    (its two lower words; the upper two are the key's s₀, s₁) gives normals 2p and 2p + 1.

    Parameters
    ----------
    key : (4,) or (B, 4) uint32
        The streams' key words (:func:`noise_key`).
    first : int
        The number of the first normal.
    n : int
        How many.

    Returns
    -------
    (n,) or (B, n) float64
    """
    p = np.arange(first // 2, (first + n + 1) // 2 + 1, dtype=np.uint64)
    k = np.asarray(key, dtype=np.uint64)[..., None, :]  # (…, 1, 4) against p's (P,)
    ctr = np.stack(np.broadcast_arrays(p & np.uint64(0xFFFFFFFF), p >> np.uint64(32),
                                       k[..., 2], k[..., 3]), -1)
    x = philox4x32_10(ctr, k[..., :2]).astype(np.uint64)
    top52 = lambda hi, lo: ((hi << np.uint64(32)) | lo) >> np.uint64(12)  # noqa: E731
    u1 = (2.0 * top52(x[..., 0], x[..., 1]) + 1.0) * 2.0 ** -53
    u2 = (2.0 * top52(x[..., 2], x[..., 3]) + 1.0) * 2.0 ** -53
    r = np.sqrt(-2.0 * np.log(u1))
    z = np.stack([r * np.cos(2 * np.pi * u2), r * np.sin(2 * np.pi * u2)], -1)
    z = z.reshape(z.shape[:-2] + (-1,))
    lo = first - 2 * (first // 2)
    return z[..., lo:lo + n]


__all__ = ["DATASET", "CALIBRATION", "trajectory_seed", "generator", "noise_key", "philox4x32_10",
           "standard_normals_reference"]
