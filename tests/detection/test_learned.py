"""The learned detector: fitted on one small dataset, it ranks the faults of another far
above chance, survives saving, and refuses a dataset whose series are stored otherwise."""

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from drinsgen.detection.learned import (LearnedSettings, class_weights, fit_learned,
                                        load_learned)
from drinsgen.detection.offline import run_offline

#: Λ² close to the one the calibration learns for the default rnstf filter, given so that
#: the fixture skips the calibration run
NORMALISATION = "filter.normalisation=[0.245,0.243,0.247,0.0376,0.0376,1.59,1.26,0.996,0.997]"
#: the demo faults (0.1-0.3 deg/h, 1-3 mg; onsets in [1 h, 2 h]) stored as 60 s means
DESIGN = ("n_trajectories=16", "duration_h=3", "store.reduce=mean", NORMALISATION)


def _make(tmp_path_factory, name, *overrides):
    from conftest import generated_dataset
    return generated_dataset(tmp_path_factory, name, *DESIGN, *overrides)


@pytest.fixture(scope="module")
def train(tmp_path_factory):
    return _make(tmp_path_factory, "train", "seed=0")


@pytest.fixture(scope="module")
def test(tmp_path_factory):
    return _make(tmp_path_factory, "test", "seed=1")


def auc(record, fault_sensor):
    """AUC of the per-run maxima before the onset (every run) against after it (faults)."""
    v = record.verdicts
    pos = v.score_post[fault_sensor >= 0]
    return roc_auc_score(np.r_[np.zeros(len(v.score_pre)), np.ones(len(pos))], np.r_[v.score_pre, pos])


def test_fitted_on_one_dataset_it_beats_chance_on_another(train, test, tmp_path):
    det = fit_learned(train, LearnedSettings())
    record = run_offline(det, test)
    s = test.labels["fault_sensor"]
    assert auc(record, s) > 0.8
    v = record.verdicts
    assert v.post_onset_alarm[s >= 0].mean() > 0.8  # most faults alarm at the default threshold
    assert (v.n_alarms_pre_onset > 0).mean() < 0.25
    assert (v.sensor[~v.alarm] == -1).all() and record.isolates
    # saved and loaded, it gives the same record; its metadata says what it was fitted on
    path = det.save(str(tmp_path / "m" / "learned.joblib"))
    back = load_learned(path, test)
    again = run_offline(back, test)
    np.testing.assert_array_equal(again.verdicts.score_post, v.score_post)
    meta = back.metadata
    assert meta["training"]["config_hash"] == train.attrs["config_hash"]
    assert meta["features"]["every_s"] == 60.0 and meta["features"]["reduce"] == "mean"
    assert {"sklearn_version", "drinsgen_version"} <= set(meta)
    # a stricter decision alarms no more often
    strict = run_offline(load_learned(path, test, threshold=0.9, confirm_s=300), test)
    assert strict.verdicts.n_alarms.sum() <= v.n_alarms.sum()


def test_a_dataset_stored_otherwise_is_refused(train, tmp_path, tmp_path_factory):
    path = fit_learned(train, LearnedSettings()).save(str(tmp_path / "m.joblib"))
    other = _make(tmp_path_factory, "sampled", "n_trajectories=2", "duration_h=0.5",
                  "faults=none", "store.reduce=sample")
    with pytest.raises(ValueError, match="reduce=mean; dataset .* has reduce=sample"):
        load_learned(path, other)
    with pytest.raises(ValueError, match="no faulty samples"):
        fit_learned(other, LearnedSettings(settle_s=0.0))
    with pytest.raises(ValueError, match="learned.classifier: 'svm'; allowed: logistic, hgb"):
        fit_learned(train, LearnedSettings(classifier="svm"))
    with pytest.raises(FileNotFoundError, match="model: .*nope.joblib: no such file"):
        load_learned(str(tmp_path / "nope.joblib"))
    (tmp_path / "foreign.joblib").write_text("not a model")
    with pytest.raises(ValueError, match="not a drinsgen learned-detector file"):
        load_learned(str(tmp_path / "foreign.joblib"))


@pytest.mark.slow
def test_gradient_boosting_also_beats_chance(train, test):
    det = fit_learned(train, LearnedSettings(classifier="hgb"))
    assert "hgb classifier" in det.description
    assert auc(run_offline(det, test), test.labels["fault_sensor"]) > 0.8


def test_classes_are_balanced_none_against_the_faults():
    y = np.array([0] * 90 + [3] * 8 + [7] * 2)
    w = class_weights(y)
    assert np.isclose(w[y == 0].sum(), w[y > 0].sum())
    assert np.isclose(w[y == 3].sum(), w[y == 7].sum())


def test_the_training_rows_do_not_depend_on_the_block_size(train):
    """Subsampled rows are drawn per (run, sample): any batch gives the same training set."""
    from drinsgen.detection.learned import training_rows
    from drinsgen.detection.offline import dataset_settings
    settings = LearnedSettings(max_rows=2000)
    sigma0 = dataset_settings(train)[1].sigma0
    (xa, ya), (xb, yb) = (training_rows(train, settings, sigma0, batch=b) for b in (3, 16))
    assert len(ya) == 2000
    np.testing.assert_array_equal(ya, yb)
    np.testing.assert_array_equal(xa, xb)
