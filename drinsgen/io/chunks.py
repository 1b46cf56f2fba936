"""A shard's streamed series written chunk by chunk, each compressed once by the writer.

A series (``observations/z``, the residuals, …) is an HDF5 dataset with the standard
shuffle and deflate filters (HDF5's ``H5Z_FILTER_SHUFFLE`` then ``H5Z_FILTER_DEFLATE``), so
that any HDF5 reader, h5py, MATLAB or the HDF5 tools, decompresses it with its own zlib.
The writer does not let HDF5 apply those filters: HDF5 deflates with zlib at 42–52 MB/s on
these float32s, whose low byte planes are noise, and it did so on one of the two cores
the kernels need (≈ 36 s of processor time for the 1.5 GB of a ``realistic`` full split's
observations at 1 s; docs/performance.md). Here each chunk is assembled from the
pipeline's slices in memory, shuffled (a byte transpose), deflated by ISA-L (``isal``, its
zlib-format stream at 0.4 GB/s) and handed to HDF5 whole with ``H5Dwrite_chunk``
(:meth:`h5py.h5d.DatasetID.write_direct_chunk`), which stores the bytes as they are. The
values read back are the same bits whatever the compression; only the file's bytes
depend on it, which is why a shard's layout is no part of its config hash.
"""

from __future__ import annotations

import itertools

import h5py
import numpy as np
from isal import isal_zlib

#: the deflate levels of ISA-L (``store.compression_level``): 1 is the fastest that
#: compresses a float32's sign and exponent plane (0 only Huffman-codes), 3 the smallest
LEVELS = (1, 2, 3)


def shuffle(chunk: np.ndarray) -> bytes:
    """HDF5's shuffle filter: the first byte of every element, then every second byte, ….

    Parameters
    ----------
    chunk : ndarray
        A whole chunk, C-contiguous.
    """
    planes = chunk.view(np.uint8).reshape(-1, chunk.itemsize)
    return np.ascontiguousarray(planes.T).tobytes()


def unshuffle(data: bytes, shape: tuple, dtype) -> np.ndarray:
    """The inverse of :func:`shuffle`: a chunk from its byte planes.

    Parameters
    ----------
    data : bytes
        The planes, as :func:`shuffle` gives them.
    shape : tuple of int
        The chunk's shape.
    dtype : numpy dtype
        Its elements' type.
    """
    size = np.dtype(dtype).itemsize
    planes = np.frombuffer(data, dtype=np.uint8).reshape(size, -1)
    return np.ascontiguousarray(planes.T).view(dtype).reshape(shape)


class ChunkedSeries:
    """Assembles the slices of one (N, T, …) dataset into its chunks and writes each chunk
    once it holds every value it will get from the rows being written.

    The pipeline writes a batch's rows a few samples at a time, in time order, and batch
    after batch. A chunk whose rows all lie in one batch is complete, and written, once that
    batch has reached the chunk's last sample; it is in memory until then (for a batch, a
    row of chunks along the trajectories, two rows where a write straddles chunks in time).
    A chunk shared by two batches (a batch size that is no multiple of
    ``chunk_trajectories``) is written with the first batch's rows and the fill value
    elsewhere, and read back, decompressed, when the next batch reaches it.

    Parameters
    ----------
    dataset : h5py.Dataset
        Chunked; with the shuffle and deflate filters when ``level`` is given, none when not.
    level : int or None
        ISA-L's deflate level (:data:`LEVELS`), or None to store the chunks as they are.
    """

    def __init__(self, dataset: h5py.Dataset, level: int | None):
        filters = ("gzip", True) if level is not None else (None, False)
        if (dataset.compression, dataset.shuffle) != filters or dataset.chunks is None \
                or dataset.chunks[2:] != dataset.shape[2:]:
            raise ValueError(f"{dataset.name}: chunks {dataset.chunks} of {dataset.shape}, filters "
                             f"{dataset.compression}, shuffle {dataset.shuffle}; allowed: chunks "
                             f"whole along the components, with {filters[0]} and shuffle "
                             f"{filters[1]} for level {level}")
        self.dataset = dataset
        self.level = level
        self.chunk = dataset.chunks
        self.shape = dataset.shape
        self.dtype = dataset.dtype
        #: chunk index → [buffer, values held, values expected once the batch has written]
        self._open: dict[tuple, list] = {}
        #: chunk index → values written to the file so far, for a chunk shared by batches
        self._partial: dict[tuple, int] = {}
        self._rest = int(np.prod(self.chunk[2:], dtype=np.int64))

    def _extent(self, index: int, axis: int) -> range:
        lo = index * self.chunk[axis]
        return range(lo, min(lo + self.chunk[axis], self.shape[axis]))

    def _opened(self, key: tuple, rows: range) -> list:
        entry = self._open.get(key)
        if entry is None:
            own = self._extent(key[0], 0)
            batch_rows = len(range(max(own.start, rows.start), min(own.stop, rows.stop)))
            expected = batch_rows * len(self._extent(key[1], 1)) * self._rest
            held = self._partial.pop(key, 0)
            buffer = self._read(key) if held else np.zeros(self.chunk, dtype=self.dtype)
            entry = self._open[key] = [buffer, held, held + expected]
        return entry

    def write(self, b0: int, s0: int, values: np.ndarray) -> None:
        """Put ``values`` at rows ``b0:b0+b`` and samples ``s0:s0+s``; write what completes.

        Parameters
        ----------
        b0, s0 : int
            First row and first sample of the slice.
        values : (b, s, …) ndarray
            Of the dataset's dtype: every row of one batch (the rows that batch gives each
            chunk), at some of its samples. A chunk counts the values it is given, so a
            sample written twice, or a batch's rows split over two writes, leaves chunks
            incomplete, found by :meth:`incomplete` (the shard writer's ``finish``).
        """
        cb, ct = self.chunk[:2]
        b, s = values.shape[:2]
        if (b0 < 0 or s0 < 0 or b0 + b > self.shape[0] or s0 + s > self.shape[1]
                or values.shape[2:] != self.shape[2:]):
            raise ValueError(f"{self.dataset.name}: slice rows {b0}:{b0 + b}, samples "
                             f"{s0}:{s0 + s} of {values.shape[2:]}; allowed: within its "
                             f"{self.shape[:2]}, of {self.shape[2:]}")
        rows = range(b0, b0 + b)
        for i, j in itertools.product(range(b0 // cb, -(-(b0 + b) // cb)),
                                      range(s0 // ct, -(-(s0 + s) // ct))):
            r0, r1 = max(b0, i * cb), min(b0 + b, (i + 1) * cb)
            t0, t1 = max(s0, j * ct), min(s0 + s, (j + 1) * ct)
            entry = self._opened((i, j), rows)
            entry[0][r0 - i * cb:r1 - i * cb, t0 - j * ct:t1 - j * ct] = \
                values[r0 - b0:r1 - b0, t0 - s0:t1 - s0]
            entry[1] += (r1 - r0) * (t1 - t0) * self._rest
            if entry[1] == entry[2]:
                self._store((i, j))

    def _store(self, key: tuple) -> None:
        buffer, held, _ = self._open.pop(key)
        if held < len(self._extent(key[0], 0)) * len(self._extent(key[1], 1)) * self._rest:
            self._partial[key] = held  # the next batch's rows are still to come
        if self.level is None:
            data = buffer.tobytes()
        else:
            data = isal_zlib.compress(shuffle(buffer), self.level)
        self.dataset.id.write_direct_chunk(self._offset(key), data, filter_mask=0)

    def _offset(self, key: tuple) -> tuple:
        """The first element of chunk ``key`` (its index along the rows and the samples)."""
        return (key[0] * self.chunk[0], key[1] * self.chunk[1]) + (0,) * (len(self.chunk) - 2)

    def _read(self, key: tuple) -> np.ndarray:
        _, data = self.dataset.id.read_direct_chunk(self._offset(key))
        if self.level is None:
            return np.frombuffer(data, dtype=self.dtype).reshape(self.chunk).copy()
        return unshuffle(isal_zlib.decompress(data), self.chunk, self.dtype)

    def incomplete(self) -> list[tuple]:
        """The chunks still in memory or written with rows to come: none once every row of
        every batch has been written."""
        return sorted(set(self._open) | set(self._partial))


__all__ = ["LEVELS", "shuffle", "unshuffle", "ChunkedSeries"]
