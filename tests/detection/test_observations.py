"""What the detectors on z share: the interval means' changes, whatever the chunks, and the
threshold at a false-alarm rate, on hand-built scores whose alarm counts are known."""

import numpy as np
import pytest
import torch

from drinsgen.detection.observations import BinnedChanges, check_stored, held, stored_like, threshold_for_rate


def test_binned_changes_are_the_change_of_the_interval_means_in_sigma():
    rng = np.random.default_rng(0)
    sigma = np.array([1e-5, 2e-5, 3e-5, 0.01, 0.01, 1e-6, 1e-6, 0.5, 0.5])
    z = rng.normal(size=(2, 100, 9)) * sigma
    S = 4
    means = (z[:, :100 // S * S] / sigma).reshape(2, -1, S, 9).mean(2)
    expected = np.diff(means, axis=1, prepend=means[:, :1])
    for chunk in (100, 7, 1):
        bins = BinnedChanges(sigma, S)
        parts, ends = [], []
        for i in range(0, 100, chunk):
            dm, last = bins.update(torch.from_numpy(z[:, i:i + chunk]))
            parts.append(dm.numpy())
            ends.extend(i + last)
        np.testing.assert_allclose(np.concatenate(parts, 1), expected, rtol=1e-12, atol=1e-12)
        assert ends == list(range(S - 1, 100, S))  # each bin's last sample


def test_held_keeps_the_last_complete_bin():
    values = torch.tensor([[10.0, 20.0]])
    out, carry = held(values, np.array([1, 3]), 5, torch.tensor([7.0]))
    assert out.tolist() == [[7.0, 10.0, 10.0, 20.0, 20.0]] and carry.tolist() == [20.0]


def test_the_threshold_is_the_lowest_level_at_the_rate():
    hour = 3600.0
    t = np.arange(1, 11) * hour  # ten samples of an hour
    score = np.array([[0, 5, 0, 5, 0, 3, 0, 1, 0, 0]], dtype=float)
    # alarms of score > h: 4 below 1, 3 in [1, 3), 2 in [3, 5), none from 5 on
    two = threshold_for_rate(score, t, np.array([np.inf]), 0.2)
    assert 3 <= two["threshold"] < 5 and two["false_alarms"] == 2 and two["hours"] == 10
    assert threshold_for_rate(score, t, np.array([np.inf]), 0.1)["threshold"] >= 5
    # only the stretch before the end counts: 4 h, the 5s; two alarms allowed at 0.5/h
    early = threshold_for_rate(score, t, np.array([4.5 * hour]), 0.5)
    assert early["hours"] == 4 and early["false_alarms"] <= 2 and early["threshold"] < 5
    # the count need not fall with h (one long alarm splits into two): above every level
    # that breaks the rate, not the lowest level that meets it
    dip = np.array([[0, 2, 1.5, 2, 0]], dtype=float)
    cut = threshold_for_rate(dip, t[:5], np.array([np.inf]), 0.2)  # one alarm in 5 h
    assert cut["threshold"] >= 2 and cut["false_alarms"] == 0
    with pytest.raises(ValueError, match="false_alarm_per_h: 0; allowed: > 0"):
        threshold_for_rate(score, t, np.array([np.inf]), 0)
    with pytest.raises(ValueError, match="no fault-free stretch"):
        threshold_for_rate(score, t, np.array([0.0]), 0.1)


class Stored:
    """What check_stored reads of a dataset: its root attributes, σ of z and its name."""

    def __init__(self, name, **attrs):
        self.name, self.attrs, self.observation_sigma = name, dict(dt_s=1.0, every_s=60.0, **attrs), np.ones(9)


@pytest.mark.parametrize("fitted,applied,ok", [
    # z at the filter step (each sample is its step) against 10 s means: the same 60 s bins
    (dict(z_every_s=1.0, reduce="sample"), dict(z_every_s=10.0, reduce="sample", z_reduce="mean"), True),
    (dict(z_every_s=20.0, reduce="mean"), dict(z_every_s=10.0, reduce="sample", z_reduce="mean"), True),
    # samples every 10 s are not means: refused against either
    (dict(z_every_s=1.0, reduce="sample"), dict(z_every_s=10.0, reduce="sample"), False),
    (dict(z_every_s=10.0, reduce="sample", z_reduce="mean"), dict(z_every_s=10.0, reduce="mean", z_reduce="sample"), False),
    (dict(z_every_s=10.0, reduce="sample"), dict(z_every_s=10.0, reduce="sample"), True),
])
def test_observations_alike_when_both_are_means_of_the_filter_steps(fitted, applied, ok):
    train, test = Stored("train", **fitted), Stored("test", **applied)
    if ok:
        check_stored(stored_like(train), test, "model m")
    else:
        with pytest.raises(ValueError, match=r"model m: fitted on observations stored with (z_every_s|reduce)=.*; "
                                             r"dataset test has (z_every_s|reduce)="):
            check_stored(stored_like(train), test, "model m")


def test_a_fitted_detectors_input_at_another_interval_only_where_the_fit_was_of_step_means():
    from drinsgen.detection.observations import input_bins
    means = stored_like(Stored("fit", z_every_s=20.0, reduce="mean"))
    samples = stored_like(Stored("fit", z_every_s=20.0, reduce="sample"))
    assert input_bins(means, 60.0, 10.0, "window").S == 6  # 10 s means: six to a 60 s bin
    assert input_bins(samples, 60.0, 20.0, "window").S == 3  # the fit's own interval
    with pytest.raises(ValueError, match="sequence: trained on z every 20 s; its input comes every 10 s"):
        input_bins(samples, 60.0, 10.0, "sequence", "trained")
    with pytest.raises(ValueError, match=r"window.bin_s: 60; allowed: a whole multiple .* \(25 s\)"):
        input_bins(means, 60.0, 25.0, "window")
