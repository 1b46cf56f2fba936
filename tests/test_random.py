"""Per-trajectory random streams: the numbers depend on the seed and the trajectory only."""

import numpy as np

from drinsgen.random import NoiseStreams, generator


def test_noise_is_each_trajectorys_own_stream_whatever_the_chunks_and_prefetches():
    """Drawn in chunks of any length, with background prefetches of the right or the wrong
    length, trajectory i gets the first draws of its own generator, in (step, channel)
    order."""
    indices = [3, 70, 71, 500] + list(range(100, 240))  # enough for two filling threads
    want = np.stack([generator(7, i, "noise").standard_normal((230, 33)) for i in indices])
    streams = NoiseStreams(7, indices)
    got = [streams.next(50, 33).copy()]
    streams.prefetch(50, 33)  # the right length
    got.append(streams.next(50, 33).copy())
    streams.prefetch(60, 33)  # too long: the next call takes 30, the one after the rest
    got.append(streams.next(30, 33).copy())
    got.append(streams.next(80, 33).copy())
    streams.prefetch(20, 33)
    got.append(streams.next(20, 33).copy())
    assert np.array_equal(np.concatenate(got, 1), want)
    assert not np.array_equal(want[0], want[1])


def test_a_returned_block_survives_the_next_prefetch():
    streams = NoiseStreams(7, range(150))
    first = streams.next(40, 33)
    kept = first.copy()
    streams.prefetch(40, 33)
    second = streams.next(40, 33)
    assert np.array_equal(first, kept) and not np.array_equal(first, second)
