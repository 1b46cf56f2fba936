"""Per-trajectory random streams: the numbers depend on the seed and the trajectory only,
and the per-step noise is Philox4x32-10 with the Box-Muller transform."""

import numpy as np
import pytest
from scipy import stats

from drinsgen.kernels.noise import standard_normals
from drinsgen.model.streams import noise_key, philox4x32_10, standard_normals_reference
from drinsgen.truth.noise import NoiseStreams

#: Random123's known-answer vectors for Philox4x32-10 (its tests/kat_vectors): counter, key, out
RANDOM123_KAT = [
    ((0, 0, 0, 0), (0, 0), (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
    ((0xFFFFFFFF,) * 4, (0xFFFFFFFF,) * 2, (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD)),
    ((0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344), (0xA4093822, 0x299F31D0),
     (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1)),
]


@pytest.mark.parametrize("counter,key,want", RANDOM123_KAT)
def test_philox_gives_random123s_known_answers(counter, key, want):
    assert tuple(int(w) for w in philox4x32_10(counter, key)) == want


def test_compiled_normals_are_the_box_muller_transform_of_the_philox_words():
    """The kernel (written-out ln, sin, cos, vectorised) against numpy's log, cos and sin of
    the same uniforms from the reference Philox, at odd and even starts and lengths, and at
    a counter beyond 2³² pairs (the high counter word)."""
    keys = np.stack([noise_key(3, i) for i in range(5)])
    for first, n in [(0, 1000), (1, 999), (7, 2), (2 ** 33 + 3, 301)]:
        got = np.empty((5, n))
        standard_normals(keys, first, got)
        want = np.stack([standard_normals_reference(k, first, n) for k in keys])
        assert np.abs(got - want).max() < 4e-14
        assert not np.array_equal(got[0], got[1])


def test_noise_is_each_trajectorys_own_stream_whatever_the_chunks():
    """Drawn in chunks of any length and any batch, trajectory i gets the first normals of
    its own stream, in (step, channel) order."""
    indices = [3, 70, 71, 500]
    streams = NoiseStreams(7, indices)
    got = np.concatenate([streams.next(n, 33).copy() for n in (50, 1, 29, 150)], 1)
    alone = NoiseStreams(7, [71]).next(230, 33)
    assert np.array_equal(got[2], alone[0])
    want = np.stack([standard_normals_reference(noise_key(7, i), 0, 230 * 33) for i in indices])
    assert np.abs(got.reshape(4, -1) - want).max() < 4e-14
    with pytest.raises(ValueError, match="channels"):
        streams.next(10, 12)


def test_a_returned_block_survives_the_next_call():
    streams = NoiseStreams(7, range(150))
    first = streams.next(40, 33)
    kept = first.copy()
    second = streams.next(40, 33)
    assert np.array_equal(first, kept) and not np.array_equal(first, second)


def test_noise_is_standard_normal_and_uncorrelated():
    """4·10⁶ draws: the normal CDF (Kolmogorov-Smirnov at the 10⁻³ level), the first four
    moments and the 4σ tail within 5 standard errors; and no correlation between the two
    normals of a Box-Muller pair, neighbouring channels, consecutive steps or trajectories
    (|ρ| < 5/√n)."""
    z = NoiseStreams(11, range(40)).next(3000, 33)  # (40, 3000, 33)
    x = z.ravel()
    n = x.size
    assert stats.kstest(x, "norm").pvalue > 1e-3
    assert abs(x.mean()) < 5 / np.sqrt(n)
    assert abs(x.var() - 1) < 5 * np.sqrt(2 / n)
    assert abs(stats.skew(x)) < 5 * np.sqrt(6 / n)
    assert abs(stats.kurtosis(x)) < 5 * np.sqrt(24 / n)
    tail = 2 * stats.norm.sf(4.0)
    assert abs((np.abs(x) > 4).mean() - tail) < 5 * np.sqrt(tail / n)
    pairs = x.reshape(-1, 2)  # trajectory rows hold an even count, so these are the pairs
    lags = {"pair": (pairs[:, 0], pairs[:, 1]), "channel": (z[..., :-1], z[..., 1:]),
            "step": (z[:, :-1], z[:, 1:]), "trajectory": (z[:-1], z[1:])}
    for what, (a, b) in lags.items():
        rho = np.corrcoef(a.ravel(), b.ravel())[0, 1]
        assert abs(rho) < 5 / np.sqrt(a.size), what
