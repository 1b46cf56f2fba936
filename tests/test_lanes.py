"""Lane vectors of the compiled kernels: elementwise IEEE arithmetic, whatever the lane."""

import numpy as np

from drinsgen import lanes  # first: it sets the code generator's vector width
from drinsgen.lanes import LANES
from numba import njit
from numba.core import config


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
        with lanes.slp_vectorised():
            got = _rank_update(P, W)
        want = P.copy()
        for r in range(4):  # the same order of operations, one lane at a time in numpy
            want = want - W[r][:, None, :] * W[r][None, :, :]
        assert got.dtype == dtype
        assert np.array_equal(got, want)
        # a lane's result does not depend on the other lanes
        P2, W2 = P.copy(), W.copy()
        P2[..., 1:], W2[..., 1:] = 0, 0
        with lanes.slp_vectorised():
            assert np.array_equal(_rank_update(P2, W2)[..., 0], got[..., 0])


def test_slp_switch_restores_numbas_setting():
    before = config.SLP_VECTORIZE
    with lanes.slp_vectorised():
        assert config.SLP_VECTORIZE == 1
    assert config.SLP_VECTORIZE == before
