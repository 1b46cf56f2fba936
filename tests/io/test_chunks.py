"""The series' chunks as the writer compresses them: HDF5's own filters read them back."""

import zlib

import h5py
import numpy as np
import pytest

from drinsgen.io.chunks import ChunkedSeries, shuffle, unshuffle


def _dataset(f, name, shape, chunks, level):
    filters = dict(compression="gzip", compression_opts=level, shuffle=True) if level else {}
    return f.create_dataset(name, shape=shape, dtype=np.float32, chunks=chunks, **filters)


def _write_in_batches(series, values, batch, step):
    """As the pipeline writes: each batch's rows ``step`` samples at a time, batch after batch."""
    for b0 in range(0, values.shape[0], batch):
        for s0 in range(0, values.shape[1], step):
            series.write(b0, s0, values[b0:b0 + batch, s0:s0 + step])


@pytest.mark.parametrize("level", [1, 3, None])
@pytest.mark.parametrize("shape,chunks,batch,step", [
    ((10, 23, 9), (4, 5, 9), 4, 7),     # batches on chunk rows; writes across time chunks
    ((10, 23, 9), (4, 5, 9), 3, 5),     # batches straddle chunk rows: read back, completed
    ((10, 23, 9), (4, 5, 9), 1, 7),     # four batches share each chunk row
    ((7, 40), (4, 16), 7, 40),          # one write; edge chunks in both directions
    ((9, 31, 2, 2), (2, 4, 2, 2), 5, 3),
])
def test_what_hdf5_reads_back_is_what_was_written(tmp_path, level, shape, chunks, batch, step):
    rng = np.random.default_rng(3)
    values = rng.standard_normal(shape).astype(np.float32)
    values[0, 0] = np.nan  # the bits, not only the numbers
    with h5py.File(tmp_path / "s.h5", "w") as f:
        series = ChunkedSeries(_dataset(f, "x", shape, chunks, level), level)
        _write_in_batches(series, values, batch, step)
        assert series.incomplete() == []
    with h5py.File(tmp_path / "s.h5", "r") as f:  # HDF5's inflate and unshuffle, not ours
        back = f["x"][...]
        assert (f["x"].compression, f["x"].shuffle) == (("gzip", True) if level else (None, False))
    assert back.view(np.int32).tobytes() == values.view(np.int32).tobytes()


def test_a_chunk_is_hdf5s_shuffle_and_a_zlib_stream():
    """The bytes on disk are what HDF5's shuffle filter makes (compared with a chunk HDF5
    shuffled itself) deflated in the zlib format that HDF5's filter and any zlib inflate."""
    values = np.random.default_rng(4).standard_normal((16, 64, 3)).astype(np.float32)
    with h5py.File("mem.h5", "w", driver="core", backing_store=False) as f:
        by_hdf5 = f.create_dataset("a", data=values, chunks=values.shape, shuffle=True)
        _, planes = by_hdf5.id.read_direct_chunk((0, 0, 0))
        assert shuffle(values) == planes
        series = ChunkedSeries(_dataset(f, "b", values.shape, values.shape, 2), 2)
        series.write(0, 0, values)
        _, stream = f["b"].id.read_direct_chunk((0, 0, 0))
    assert np.array_equal(unshuffle(zlib.decompress(stream), values.shape, np.float32), values)
    assert len(stream) < values.nbytes  # the sign and exponent plane compresses


def test_a_chunk_not_given_all_its_values_is_reported_not_written():
    values = np.ones((4, 10), dtype=np.float32)
    with h5py.File("mem.h5", "w", driver="core", backing_store=False) as f:
        series = ChunkedSeries(_dataset(f, "x", (4, 10), (4, 5), 1), 1)
        series.write(0, 0, values[:, :7])
        assert series.incomplete() == [(0, 1)]  # samples 7-9 of the second chunk never came
        assert f["x"].id.get_num_chunks() == 1
        with pytest.raises(ValueError, match=r"/x: slice rows 0:4, samples 8:11 of \(\); allowed: within"):
            series.write(0, 8, np.ones((4, 3), dtype=np.float32))


def test_a_batch_leaves_nothing_in_memory_and_the_next_completes_what_it_shares():
    """Batches of 3 rows on chunks of 4: once a batch has written every sample, each chunk
    it touched is in the file (not held for the next batch, which for z at 1 s would be a
    whole run of chunks); the chunk the two share is read back and completed."""
    values = np.arange(6 * 10, dtype=np.float32).reshape(6, 10)
    with h5py.File("mem.h5", "w", driver="core", backing_store=False) as f:
        series = ChunkedSeries(_dataset(f, "x", (6, 10), (4, 5), 1), 1)
        _write_in_batches(series, values[:3], 3, 4)
        assert f["x"].id.get_num_chunks() == 2  # rows 0-3, both time chunks, row 3 to come
        assert series.incomplete() == [(0, 0), (0, 1)]
        for s0 in range(0, 10, 4):
            series.write(3, s0, values[3:, s0:s0 + 4])
        assert series.incomplete() == [] and f["x"].id.get_num_chunks() == 4
        assert np.array_equal(f["x"][...], values)


def test_a_dataset_the_series_cannot_write_is_refused_naming_it():
    with h5py.File("mem.h5", "w", driver="core", backing_store=False) as f:
        with pytest.raises(ValueError, match=r"/x: chunks \(4, 5, 3\) of \(4, 10, 9\).*allowed: chunks whole"):
            ChunkedSeries(_dataset(f, "x", (4, 10, 9), (4, 5, 3), 1), 1)
        with pytest.raises(ValueError, match=r"/y: .*filters None, shuffle False; allowed: .* with gzip and shuffle True"):
            ChunkedSeries(_dataset(f, "y", (4, 10), (4, 5), None), 1)
