"""The written-out ln, cos and sin of the compiled kernels against numpy's."""

import numpy as np
from numba import njit

from drinsgen.kernels.elementary import cos_sin_turn, ln


@njit
def _ln_all(x, out):
    for i in range(x.shape[0]):
        out[i] = ln(x[i])


@njit
def _cos_sin_all(u, c, s):
    for i in range(u.shape[0]):
        c[i], s[i] = cos_sin_turn(u[i])


def test_ln_is_within_two_units_in_the_last_place_of_numpys():
    rng = np.random.default_rng(0)
    x = np.concatenate([
        np.exp(rng.uniform(-700, 700, 200_000)),  # the whole exponent range
        1.0 + rng.uniform(-1e-3, 1e-3, 100_000),  # near 1, where ln x → 0
        np.nextafter(1.0, [0.0, 2.0]), [1.0, 2.0, 0.5, np.sqrt(2.0), np.sqrt(0.5), np.e],
        [2.2250738585072014e-308, 1.7976931348623157e308],  # the ends of the normal range
    ])
    got = np.empty_like(x)
    _ln_all(x, got)
    want = np.log(x)
    ulp = np.spacing(np.abs(want))
    assert np.all(np.abs(got - want) <= 2 * ulp)
    assert got[np.flatnonzero(x == 1.0)[0]] == 0.0


def test_ln_outside_the_normal_range_is_nan():
    x = np.array([0.0, -1.0, 1e-310, np.inf, -np.inf, np.nan])
    got = np.empty_like(x)
    _ln_all(x, got)
    assert np.isnan(got).all()


def test_cos_sin_of_turns_are_within_1e15_of_numpys():
    rng = np.random.default_rng(1)
    u = np.concatenate([rng.uniform(0, 1, 300_000), np.arange(9) / 8, [1e-17, 1 - 2 ** -53]])
    c, s = np.empty_like(u), np.empty_like(u)
    _cos_sin_all(u, c, s)
    assert np.abs(c - np.cos(2 * np.pi * u)).max() < 1e-15
    assert np.abs(s - np.sin(2 * np.pi * u)).max() < 1e-15
    assert np.abs(c * c + s * s - 1.0).max() < 4e-16
    # the exact angles: quarter turns are exact, eighth turns within an ulp of √½
    assert (c[300_000::2][:5] == [1, 0, -1, 0, 1]).all() and (s[300_000::2][:5] == [0, 1, 0, -1, 0]).all()
