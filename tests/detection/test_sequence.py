"""The sequence detector (a causal TCN on the raw observations z): trained on one small
dataset with its threshold set on a second, it finds the large faults of a third far above
chance; its statistic at a sample never depends on later samples; the same seed trains the
same weights; a dataset stored otherwise is refused."""

import dataclasses
import os

import numpy as np
import pytest
import torch
from sklearn.metrics import roc_auc_score

from drinsgen.detection.base import DetectorInput, DetectorMeta
from drinsgen.detection.observations import dataset_changes
from drinsgen.detection.offline import run_offline
from drinsgen.detection.sequence import (CausalTCN, SequenceDetector, SequenceSettings,
                                         fit_sequence, load_sequence, save_sequence,
                                         sequence_log_odds)

#: Λ² close to the one the calibration learns for the default rnstf filter, given so that
#: the fixtures skip the calibration run
NORMALISATION = "filter.normalisation=[0.245,0.243,0.247,0.0376,0.0376,1.59,1.26,0.996,0.997]"
#: the demo faults (0.1-0.3 deg/h, 1-3 mg; onsets in [1 h, 2 h]); z stored as 20 s means,
#: so that a 60 s bin holds three of them
DESIGN = ("duration_h=3", "store.reduce=mean", "store.z_every_s=20", NORMALISATION)
#: a network small enough to train in seconds on a busy CPU
SMALL = SequenceSettings(channels=16, levels=6, steps=150, crops_per_step=16)


def _make(tmp_path_factory, name, *overrides):
    from conftest import generated_dataset
    return generated_dataset(tmp_path_factory, name, *DESIGN, *overrides)


@pytest.fixture(scope="module")
def train(tmp_path_factory):
    return _make(tmp_path_factory, "train", "seed=0", "n_trajectories=24")


@pytest.fixture(scope="module")
def val(tmp_path_factory):
    return _make(tmp_path_factory, "val", "seed=2", "n_trajectories=12")


@pytest.fixture(scope="module")
def test(tmp_path_factory):
    return _make(tmp_path_factory, "test", "seed=1", "n_trajectories=16")


@pytest.fixture(scope="module")
def fitted(train, val):
    return fit_sequence(train, val, SMALL, device="cpu")


def test_it_finds_the_faults_of_held_out_runs(fitted, test, tmp_path):
    net, meta = fitted
    record = run_offline(SequenceDetector(net, meta, "cpu"), test, batch=5, samples=100)
    s = test.labels["fault_sensor"]
    v = record.verdicts
    pos = v.score_post[s >= 0]
    auc = roc_auc_score(np.r_[np.zeros(len(v.score_pre)), np.ones(len(pos))], np.r_[v.score_pre, pos])
    assert auc > 0.8  # chance: 0.5
    detected = v.post_onset_alarm[s >= 0].mean()
    false_first = (v.n_alarms_pre_onset > 0).mean()
    assert detected > 0.5 and detected > false_first + 0.3
    assert record.isolates and ((v.sensor >= -1) & (v.sensor < 12)).all()
    # saved and loaded (weights only), it gives the same record; in other batches than the
    # 5 above, to the rounding of the float32 network (a product's blocking follows its shape)
    path = save_sequence(str(tmp_path / "m" / "sequence.pt"), net, meta)
    back = load_sequence(path, test, device="cpu")
    np.testing.assert_array_equal(run_offline(back, test, batch=5, samples=100).verdicts.score_post,
                                  v.score_post)
    np.testing.assert_allclose(run_offline(back, test).verdicts.score_post, v.score_post, rtol=1e-5)
    m = back.metadata
    assert m["file_bytes"] == os.path.getsize(path)
    assert m["parameters"] == sum(p.numel() for p in net.parameters())
    assert m["training"]["config_hash"] == fitted[1]["training"]["config_hash"]
    assert m["storage"]["z_every_s"] == 20.0 and m["storage"]["reduce"] == "mean"
    assert m["training"]["seed"] == SMALL.seed and m["training"]["training_s"] > 0
    assert m["decision"]["false_alarm_per_h"] == SMALL.false_alarm_per_h


def test_the_threshold_meets_its_rate_on_the_validation_runs(fitted, val):
    """ℓ* lets at most false_alarm_per_h alarms per fault-free hour of val through, and the
    streaming detector alarms where the whole-run network output is over it."""
    net, meta = fitted
    dec = meta["decision"]
    assert dec["false_alarms"] <= dec["false_alarm_per_h"] * dec["hours"]
    record = run_offline(SequenceDetector(net, meta, "cpu"), val)
    assert record.verdicts.n_alarms_pre_onset.sum() == dec["false_alarms"]
    dm, _ = dataset_changes(val, SMALL.bin_s)
    whole = sequence_log_odds(net, dm, "cpu")
    # the statistic held at each bin's end is exp(ℓ − ℓ*): its maximum per run
    np.testing.assert_allclose(np.log(np.maximum(record.verdicts.score_pre, record.verdicts.score_post)),
                               np.minimum(whole.max(1), dec["log_odds_threshold"] + 50)
                               - dec["log_odds_threshold"], atol=1e-4)


def _hand_built(net, B=3, T=600, every=20.0):
    meta = {"storage": {"z_every_s": every, "observation_sigma": [1e-5] * 9},
            "settings": {"bin_s": 60.0}, "decision": {"log_odds_threshold": 0.0,
                                                      "false_alarm_per_h": 0.01, "name": "hand"},
            "training": {"name": "hand", "config_hash": "0"}, "parameters": 0}
    det = SequenceDetector(net, meta, "cpu")
    rng = np.random.default_rng(5)
    z = torch.from_numpy(np.cumsum(rng.normal(0, 1e-5, (B, T, 9)), 1))
    t = torch.arange(1, T + 1, dtype=torch.float64) * every
    return det, z, t


def _run(det, z, t, chunk):
    det.reset(DetectorMeta(z.shape[0], float(t[1] - t[0]), np.ones(12)))
    parts = [det.update(DetectorInput(t[i:i + chunk], z[:, i:i + chunk], {}))
             for i in range(0, z.shape[1], chunk)]
    return [torch.cat(p, 1) for p in zip(*parts)]


def test_the_statistic_is_causal_and_does_not_depend_on_the_chunks():
    torch.manual_seed(3)
    net = CausalTCN(8, 4, 3, np.ones(9)).eval()
    det, z, t = _hand_built(net)
    s, who, on = _run(det, z, t, 600)
    k = 301  # change everything from sample k on
    z2 = z.clone()
    z2[:, k:] += torch.from_numpy(np.random.default_rng(9).normal(0, 1e-4, z2[:, k:].shape))
    s2, who2, _ = _run(det, z2, t, 600)
    np.testing.assert_allclose(s2[:, :k], s[:, :k], rtol=1e-6)
    np.testing.assert_array_equal(who2[:, :k], who[:, :k])
    assert not torch.allclose(s2[:, k + 3:], s[:, k + 3:])  # the future did change its own part
    # a bin's value appears at its last sample (every third) and is held until the next
    assert (s[:, :2] == 0).all() and (s[:, 2] != 0).all()
    assert (s[:, 3:5] == s[:, 2:3]).all()
    assert torch.equal(on, s > 1)
    # fed in chunks that cut its bins (of 2: some complete none), the same statistic
    for chunk in (7, 2):
        sc, whoc, _ = _run(det, z, t, chunk)
        np.testing.assert_allclose(sc, s, rtol=1e-6)
        np.testing.assert_array_equal(whoc, who)


def test_the_same_seed_trains_the_same_weights(train, val):
    quick = SequenceSettings(channels=8, levels=3, steps=15, crops_per_step=4)
    a, _ = fit_sequence(train, val, quick, device="cpu")
    b, _ = fit_sequence(train, val, quick, device="cpu")
    c, _ = fit_sequence(train, val, dataclasses.replace(quick, seed=1), device="cpu")
    for key, value in a.state_dict().items():
        assert torch.equal(value, b.state_dict()[key]), key
    assert not all(torch.equal(v, c.state_dict()[k]) for k, v in a.state_dict().items())


def test_a_dataset_stored_otherwise_is_refused(fitted, train, val, tmp_path, tmp_path_factory):
    net, meta = fitted
    path = save_sequence(str(tmp_path / "m.pt"), net, meta)
    other = _make(tmp_path_factory, "sampled", "n_trajectories=2", "duration_h=0.5",
                  "faults=none", "store.reduce=sample", "store.z_every_s=60")
    with pytest.raises(ValueError, match=r"fitted on observations stored with z_every_s=20.0, "
                                         r"reduce=mean; dataset .* has z_every_s=60.0, reduce=sample"):
        load_sequence(path, other)
    with pytest.raises(ValueError, match="val: fitted on observations stored with"):
        fit_sequence(train, other, SMALL)
    with pytest.raises(ValueError, match="no faulty bins"):
        fit_sequence(other, other, SequenceSettings(steps=1))
    with pytest.raises(ValueError, match=r"sequence.bin_s: 30; allowed: a whole multiple .* \(20 s\)"):
        fit_sequence(train, val, SequenceSettings(bin_s=30.0))
    with pytest.raises(FileNotFoundError, match="model: .*nope.pt: no such file"):
        load_sequence(str(tmp_path / "nope.pt"))
    (tmp_path / "foreign.pt").write_text("not a model")
    with pytest.raises(ValueError, match="not a drinsgen sequence-detector file"):
        load_sequence(str(tmp_path / "foreign.pt"))


def test_a_model_fitted_on_interval_means_applies_to_means_of_another_interval(fitted, tmp_path,
                                                                            tmp_path_factory):
    """z stored as 20 s means (the fit) and as 60 s or 10 s means of the same runs: the 60 s
    bins mean the same filter steps, so the detector's record agrees (to float32 storage)."""
    net, meta = fitted
    path = save_sequence(str(tmp_path / "m.pt"), net, meta)
    runs = ("seed=1", "n_trajectories=4")
    records = []
    for every in (20, 60, 10):
        ds = _make(tmp_path_factory, f"z{every}", *runs, f"store.z_every_s={every}", "store.z_reduce=mean")
        records.append(run_offline(load_sequence(path, ds), ds))
    for other in records[1:]:
        np.testing.assert_allclose(other.verdicts.score_post, records[0].verdicts.score_post, rtol=1e-4)
        np.testing.assert_allclose(other.verdicts.score_pre, records[0].verdicts.score_pre, rtol=1e-4)


@pytest.mark.parametrize("key,value,allowed", [("channels", 2.5, 1), ("levels", 0, 1), ("kernel", 1, 2),
                                               ("steps", True, 1)])
def test_a_setting_outside_its_range_is_refused_by_name(key, value, allowed):
    with pytest.raises(ValueError, match=rf"sequence.{key}: {value}; allowed: an integer >= {allowed}"):
        SequenceSettings(**{key: value}).validate(20.0)
