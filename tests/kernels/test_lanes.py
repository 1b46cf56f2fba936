"""Lane vectors of the compiled kernels: elementwise IEEE arithmetic, whatever the lane
(that the vector width changes no bit either: tests/io/test_manifest.py regenerates a split
at the default width against its manifest made with 256-bit vectors)."""


import numpy as np
import pytest
from numba import njit
from numba.core import config

from drinsgen.kernels import compiler, lanes  # first: the code generator's settings
from drinsgen.kernels.lanes import LANES


@njit
def _rank_update(P, W):
    """P[i, j] − Σ_r W[r, i] W[r, j] for every lane, with lane vectors."""
    out = np.empty_like(P)
    for i in range(P.shape[0]):
        for j in range(P.shape[1]):
            v = lanes.load(P, i, j)
            for r in range(W.shape[0]):
                v = lanes.sub_mul(v, lanes.load(W, r, i), lanes.load(W, r, j))
            lanes.store(out, i, j, v)
    return out


def test_lane_vectors_compute_each_lane_as_plain_arithmetic():
    rng = np.random.default_rng(3)
    for dtype in (np.float64, np.float32):
        P = rng.standard_normal((5, 5, LANES)).astype(dtype)
        W = rng.standard_normal((4, 5, LANES)).astype(dtype)
        with compiler.slp_vectorised():
            got = _rank_update(P, W)
        want = P.copy()
        for r in range(4):  # the same order of operations, one lane at a time in numpy
            want = want - W[r][:, None, :] * W[r][None, :, :]
        assert got.dtype == dtype
        assert np.array_equal(got, want)
        # a lane's result does not depend on the other lanes
        P2, W2 = P.copy(), W.copy()
        P2[..., 1:], W2[..., 1:] = 0, 0
        with compiler.slp_vectorised():
            assert np.array_equal(_rank_update(P2, W2)[..., 0], got[..., 0])


@njit
def _every_helper(a, b, c, s, by_trajectory, rows, out):
    """Each helper once, on rows of (…, LANES) arrays; row k of ``out`` is one result."""
    va, vb, vc = lanes.load1(a, 0), lanes.load1(b, 0), lanes.load1(c, 0)
    lanes.store1(out, 0, lanes.splat(s))
    lanes.store1(out, 1, lanes.load(a.reshape((1, 1, a.shape[1])), 0, 0))
    lanes.store1(out, 2, lanes.load0(a[0]))
    lanes.store1(out, 3, lanes.add_scaled(vc, s, vb))
    lanes.store1(out, 4, lanes.scaled_sum(s, va, 2.0 * s, vb))
    lanes.store1(out, 5, lanes.add_mul(vc, va, vb))
    lanes.store1(out, 6, lanes.sub_mul(vc, va, vb))
    lanes.store1(out, 7, lanes.mul(va, vb))
    lanes.store1(out, 8, lanes.sub(va, vb))
    lanes.store(out.reshape((11, 1, out.shape[1])), 9, 0, vb)
    lanes.store1(out, 10, lanes.load_rows(by_trajectory, rows, 1, 0))


def test_every_lane_helper_acts_on_each_lane_alone():
    rng = np.random.default_rng(5)
    a, b, c = (rng.standard_normal((1, LANES)) for _ in range(3))
    s = 0.7
    by_trajectory = rng.standard_normal((LANES + 3, 2, 1))  # (B, n, m), trajectory first
    rows = rng.permutation(LANES + 3)[:LANES]
    out = np.zeros((11, LANES))
    with compiler.slp_vectorised():
        _every_helper(a, b, c, s, by_trajectory, rows, out)
    a, b, c = a[0], b[0], c[0]
    want = [np.full(LANES, s), a, a, c + s * b, s * a + (2.0 * s) * b, c + a * b, c - a * b,
            a * b, a - b, b, by_trajectory[rows, 1, 0]]
    for k, w in enumerate(want):
        assert np.array_equal(out[k], w), k


@njit
def _fused_helpers(a, b, one, s, minus_one, out):
    """With a = 1 + e, b = 1 − e (lanes) and s = 1 + e: four ways to form ±(a·b − 1)."""
    va, vb, v1 = lanes.load1(a, 0), lanes.load1(b, 0), lanes.load1(one, 0)
    lanes.store1(out, 0, lanes.fused_add_mul(lanes.splat(minus_one), va, vb))  # a·b − 1
    lanes.store1(out, 1, lanes.fused_sub_mul(v1, va, vb))  # 1 − a·b
    lanes.store1(out, 2, lanes.fused_add_scaled(lanes.splat(minus_one), s, vb))  # s·b − 1
    lanes.store1(out, 3, lanes.fused_scaled_sum(s, vb, minus_one, v1))  # s·b + (−1)·1


@pytest.mark.parametrize("dtype,bits", [(np.float64, 27), (np.float32, 13)])
def test_fused_multiply_adds_round_once_in_every_lane(dtype, bits):
    """(1 + e)(1 − e) − 1 = −e² exactly, for e = 2^-bits; as a product rounded to the
    nearest float (1) and then a sum it is 0.  Every lane of every fused helper must give
    ±e², whatever the lane and whether the compiler vectorised the line."""
    e = dtype(2.0 ** -bits)
    a = np.full((1, LANES), 1 + e, dtype)
    b = np.full((1, LANES), 1 - e, dtype)
    assert a[0, 0] * b[0, 0] == 1  # unfused, the product rounds to 1
    out = np.zeros((4, LANES), dtype)
    with compiler.slp_vectorised():
        _fused_helpers(a, b, np.ones((1, LANES), dtype), dtype(1 + e), dtype(-1), out)
    assert out.dtype == dtype
    for k, sign in enumerate((-1, 1, -1, -1)):
        assert np.all(out[k] == sign * e * e), k


@njit
def _lane_functions(a, s, out):
    va = lanes.load1(a, 0)
    lanes.store1(out, 0, lanes.scale(s, va))
    lanes.store1(out, 1, lanes.div(va, lanes.splat(s)))
    lanes.store1(out, 2, lanes.sqrt(lanes.positive_or(va, s)))
    lanes.store1(out, 3, lanes.at_least(va, s))


def test_lane_functions_act_on_each_lane_alone():
    a = np.linspace(-2.0, 2.0, LANES).reshape(1, LANES)
    a[0, 3] = np.nan
    out = np.zeros((4, LANES))
    with compiler.slp_vectorised():
        _lane_functions(a, 0.5, out)
    a = a[0]
    positive = np.where(a > 0, a, 0.5)  # NaN is not positive
    for k, want in enumerate((0.5 * a, a / 0.5, np.sqrt(positive), np.where(a > 0.5, a, 0.5))):
        assert np.array_equal(out[k], want, equal_nan=True), k


def test_slp_switch_restores_numbas_setting():
    before = config.SLP_VECTORIZE
    with compiler.slp_vectorised():
        assert config.SLP_VECTORIZE == 1
    assert config.SLP_VECTORIZE == before


def test_tile_rows_pad_with_the_last_trajectory():
    assert lanes.tile_rows(0, 5).tolist() == [0, 1, 2, 3, 4] + [4] * (LANES - 5)
    assert lanes.tile_rows(1, LANES + 3).tolist() == [LANES, LANES + 1, LANES + 2] + [LANES + 2] * (LANES - 3)
    assert lanes.tile_rows(0, 2 * LANES).tolist() == list(range(LANES))
