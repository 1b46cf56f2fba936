"""Stored samples: the value at each interval's end, or the interval's mean."""

import numpy as np
import pytest
import torch

from drinsgen.io.decimate import Decimator, chunk_multiple


def stream(dec, x, chunks):
    out, k0 = {}, 0
    for n in chunks:
        got = dec(k0, {"x": torch.as_tensor(x[:, k0:k0 + n])})
        if got is not None:
            s0, a = got
            for j in range(a["x"].shape[1]):
                out[s0 + j] = a["x"][:, j].numpy()
        k0 += n
    return np.stack([out[j] for j in sorted(out)], 1), sorted(out)


def test_samples_are_the_values_at_interval_ends_whatever_the_chunks():
    x = np.random.default_rng(0).normal(size=(3, 95, 2))
    got, index = stream(Decimator(10, "sample", 9), x, [37, 37, 21])
    assert index == list(range(9))
    np.testing.assert_array_equal(got, x[:, 9:90:10])  # steps 10, 20, … = positions 9, 19, …


def test_means_are_interval_means_and_the_incomplete_tail_is_dropped():
    x = np.random.default_rng(1).normal(size=(3, 95, 2))
    got, index = stream(Decimator(10, "mean", 9), x, [30, 30, 35])
    assert index == list(range(9))
    np.testing.assert_allclose(got, x[:, :90].reshape(3, 9, 10, 2).mean(2), rtol=1e-14)


def test_a_mean_chunk_must_start_on_an_interval_boundary():
    with pytest.raises(ValueError, match="store.reduce=mean"):
        Decimator(10, "mean", 9)(15, {"x": torch.zeros(1, 10)})
    assert chunk_multiple((60, 5), "mean") == 60 and chunk_multiple((60, 7), "sample") == 1
