"""The per-step white noise of a batch of trajectories, chunk by chunk.

Normal number j = step·channels + channel of trajectory ``i`` is a function of the
trajectory's four key words (:func:`drinsgen.model.streams.noise_key`) and of j alone
(counter-based Philox4x32-10 with the Box-Muller transform), so neither the batch nor the
chunk length changes the numbers.  The compiled truth kernel draws its own normals
(:meth:`NoiseStreams.take` claims them); the eager path has them drawn here.
"""

from __future__ import annotations

import numpy as np

from ..model.streams import DATASET, noise_key, standard_normals_reference


class NoiseStreams:
    """Standard-normal white noise for a batch of trajectories, chunk by chunk.

    ``next(n_steps, n_channels)`` returns a float64 array ``(B, n_steps, n_channels)``: the
    next ``n_steps`` steps of every trajectory's stream, one of two buffers kept per shape,
    so the call after next overwrites it (a fresh array of tens of MB per chunk would cost
    its first-touch page faults every chunk).  The number of channels must stay the same
    from call to call (it fixes which normal is which step's).

    Parameters
    ----------
    seed : int
        The scenario's seed.
    indices : sequence of int
        The B trajectories' global indices.
    namespace : int
        The random namespace (:data:`~drinsgen.model.streams.DATASET` or the calibration's).
    stream : str
        The stream's name within each trajectory's streams (:func:`noise_key`).
    """

    def __init__(self, seed: int, indices, namespace: int = DATASET, stream: str = "noise"):
        self._keys = np.stack([noise_key(seed, i, namespace, stream) for i in indices]) if len(indices) \
            else np.empty((0, 4), np.uint32)
        self._buffers = {}  # shape -> [two arrays]
        self._last = None  # the array the last ``next`` returned (the caller may still read it)
        self._step = 0
        self._channels = None

    def _buffer(self, shape) -> np.ndarray:
        pair = self._buffers.get(shape)
        if pair is None:
            pair = self._buffers[shape] = [np.empty(shape), np.empty(shape)]
        return pair[1] if pair[0] is self._last else pair[0]

    @property
    def keys(self) -> np.ndarray:
        """(B, 4) uint32: every trajectory's key words (:func:`noise_key`)."""
        return self._keys

    def take(self, n_steps: int, n_channels: int) -> int:
        """Claim the next ``n_steps`` steps without drawing them (a kernel that draws its own
        normals does that).

        Parameters
        ----------
        n_steps : int
            Steps claimed.
        n_channels : int
            Normals per step (the same for every call of a stream).

        Returns
        -------
        int: the number of the first of their normals, step · n_channels.
        """
        if self._channels is not None and n_channels != self._channels:
            raise ValueError(f"noise: {n_channels} channels asked, the stream has {self._channels}")
        self._channels = n_channels
        first = self._step * n_channels
        self._step += n_steps
        return first

    def next(self, n_steps: int, n_channels: int, normals=None) -> np.ndarray:
        """The next ``n_steps`` steps (B, n_steps, n_channels) of standard normals.

        Parameters
        ----------
        n_steps, n_channels : int
            Steps claimed, and the normals per step (the same for every call of a stream).
        normals : callable, optional
            ``normals(keys, first, out)`` fills ``out`` (B, k) with the normals numbered
            ``first`` on: :func:`compiled_normals` (the default, the kernel
            :func:`drinsgen.kernels.noise.standard_normals`) or :func:`reference_normals`
            (numpy's ln, cos and sin: the same numbers to ≈ 10⁻¹⁴).
        """
        first = self.take(n_steps, n_channels)
        out = self._buffer((len(self._keys), n_steps, n_channels))
        (normals or compiled_normals)(self._keys, first, out.reshape(len(self._keys), -1))
        self._last = out
        return out


def compiled_normals(keys: np.ndarray, first: int, out: np.ndarray) -> None:
    """Fill ``out`` (B, k) with each trajectory's normals ``first`` … ``first + k − 1``, by
    the compiled kernel :func:`drinsgen.kernels.noise.standard_normals`.

    Parameters
    ----------
    keys : (B, 4) uint32
        The trajectories' key words (:func:`~drinsgen.model.streams.noise_key`).
    first : int
        The number of the first normal.
    out : (B, k) float64
        Written in place.
    """
    from ..kernels.noise import standard_normals
    standard_normals(keys, first, out)


def reference_normals(keys: np.ndarray, first: int, out: np.ndarray) -> None:
    """:func:`compiled_normals` by the numpy reference
    :func:`drinsgen.model.streams.standard_normals_reference`.

    Parameters as :func:`compiled_normals`.
    """
    out[:] = standard_normals_reference(keys, first, out.shape[1])

__all__ = ["NoiseStreams", "compiled_normals", "reference_normals"]
