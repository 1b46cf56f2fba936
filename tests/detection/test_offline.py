"""The streaming reader and detectors run over a stored dataset: at every_s = dt_s the
offline record equals the one the generating pass stored, so the stored data are enough."""

import h5py
import numpy as np
import pytest
import torch

from drinsgen.detection.offline import (MissingInput, dataset_settings, make_offline_detector,
                                        run_offline, write_predictions)
from drinsgen.io.data import STREAMS, open_dataset
from drinsgen.io.storage import read_detector
from drinsgen.pipeline import run_shard

#: Λ² close to the one the calibration learns for the default rnstf filter, given so that
#: the fixture skips the calibration run
NORMALISATION = "filter.normalisation=[0.245,0.243,0.247,0.0376,0.0376,1.59,1.26,0.996,0.997]"
#: one hour stored every filter step, two shards of four runs, faults after the CUSUM settles
DESIGN = ("duration_h=1", "store.every_s=1", "faults.onset_window_h=[0.4,0.7]",
          "detectors=[cusum,chi2]", "detection.chi2.variant=rnstf", "detection.cusum.settle_s=600",
          "n_trajectories=4", NORMALISATION)


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    from conftest import run_config
    out = tmp_path_factory.mktemp("stored-1s")
    for shard in (0, 1):
        run_shard(run_config(*DESIGN, f"shard={shard}", output_dir=str(out)))
    return open_dataset(str(out))


def test_iter_chunks_equals_series_across_shards(stored):
    ds = stored
    assert len(ds.shards) == 2 and ds.n_runs == 8
    names = ["estimates/theta", "innovation/nis", "observations/z"]
    full = {n: ds.series(n) if n in ("estimates/theta",) else None for n in names}
    with h5py.File(ds.paths[0]) as f0, h5py.File(ds.paths[1]) as f1:
        for n in names[1:]:
            full[n] = np.concatenate([f0[n][...], f1[n][...]])
    T = len(ds.time_s)
    seen = {n: np.full_like(full[n], np.nan) for n in names}
    blocks = list(ds.iter_chunks(names, batch=3, samples=1000))  # blocks straddle the shards
    assert len(blocks) == 3 * 4
    for b in blocks:
        assert b.first == (b.start == 0) and b.last == (b.start + len(b.time_s) == T)
        np.testing.assert_array_equal(b.time_s, ds.time_s[b.start:b.start + len(b.time_s)])
        for n in names:
            assert b.arrays[n].shape[:2] == (len(b.runs), len(b.time_s))
            seen[n][b.runs, b.start:b.start + len(b.time_s)] = b.arrays[n]
    for n in names:
        np.testing.assert_array_equal(seen[n], full[n])
    # a subset of runs that is not contiguous within a shard
    runs = np.array([0, 2, 5, 7])
    (b,) = list(ds.iter_chunks(["estimates/theta"], batch=8, samples=T, runs=runs))
    np.testing.assert_array_equal(b.arrays["estimates/theta"], ds.series("estimates/theta", runs))


def test_iter_chunks_refuses_bad_requests(stored):
    with pytest.raises(KeyError, match="allowed: " + STREAMS[0]):
        next(stored.iter_chunks(["nope"]))
    with pytest.raises(ValueError, match="batch"):
        next(stored.iter_chunks(["residuals"], batch=0))
    with pytest.raises(IndexError, match="ascending"):
        next(stored.iter_chunks(["residuals"], runs=[3, 1]))


@pytest.mark.parametrize("name", ["rnstf_bayes", "cusum", "chi2"])
def test_offline_record_equals_the_in_pass_record(stored, name):
    ds = stored
    detection, diagnosis = dataset_settings(ds)
    offline = run_offline(make_offline_detector(name, ds, detection, diagnosis), ds,
                          batch=3, samples=700)
    in_pass = ds.detector(name)
    a, b = offline.verdicts, in_pass.verdicts
    assert b.post_onset_alarm[ds.labels["fault_sensor"] >= 0].any()  # something to compare
    for key in ("alarm", "sensor", "time_s", "post_onset_alarm", "post_onset_sensor",
                "post_onset_time_s", "n_alarms", "n_alarms_pre_onset"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    # the stored inputs are float32: the scores agree to its rounding
    np.testing.assert_allclose(a.score_pre, b.score_pre, rtol=1e-5)
    np.testing.assert_allclose(a.score_post, b.score_post, rtol=1e-5)
    np.testing.assert_array_equal(offline.curve.levels, in_pass.curve.levels)
    assert offline.isolates == in_pass.isolates


def test_a_detector_that_reads_what_is_not_stored_is_refused_by_name(stored):
    ds = stored
    detection, diagnosis = dataset_settings(ds)
    with pytest.raises(ValueError, match="kf_bayes reads the kf filter's outputs.*rnstf"):
        make_offline_detector("kf_bayes", ds, detection, diagnosis)
    detection, diagnosis = dataset_settings(ds, {"cusum": {"variant": "stf"}})
    with pytest.raises(ValueError, match="detection.cusum.variant=rnstf"):
        make_offline_detector("cusum", ds, detection, diagnosis)
    with pytest.raises(ValueError, match="detection.chi2.nope: unknown key"):
        dataset_settings(ds, {"chi2": {"nope": 1}})

    class ReadsKf:
        name, isolates, description = "kf_reader", False, ""

        def reset(self, meta):
            pass

        def update(self, chunk):
            return chunk.filters["kf"]["nis"], torch.zeros(1)

    with pytest.raises(MissingInput, match="'kf'.*stores only the rnstf filter's"):
        run_offline(ReadsKf(), ds)


def test_predictions_file_holds_the_record(stored, tmp_path):
    ds = stored
    record = run_offline(make_offline_detector("cusum", ds, *dataset_settings(ds)), ds)
    path = write_predictions(str(tmp_path / "p" / "cusum.h5"), ds, record, {"note": "x"})
    with h5py.File(path) as f:
        assert f.attrs["detector"] == "cusum" and f.attrs["config_hash"] == ds.attrs["config_hash"]
        assert f.attrs["isolates"] and f.attrs["note"] == "x" and "drinsgen_version" in f.attrs
        np.testing.assert_array_equal(f["trajectory_index"][...], np.arange(8))
        back = read_detector(f["detectors/cusum"])
    np.testing.assert_array_equal(back.verdicts.alarm, record.verdicts.alarm)
    np.testing.assert_array_equal(back.curve.first_post_s, record.curve.first_post_s)


def test_drinseval_scores_a_record_file_as_the_record_itself(stored, tmp_path):
    """A drinsgen-detect record file scored by drinseval gives the metrics of the record."""
    from drinsgen.evaluate.metrics import compute_metrics
    from drinsgen.evaluate.predictions import load_predictions
    ds = stored
    record = run_offline(make_offline_detector("cusum", ds, *dataset_settings(ds)), ds)
    path = write_predictions(str(tmp_path / "cusum.h5"), ds, record)
    loaded = load_predictions(path, ds).record
    assert loaded.name == "cusum" and loaded.curve is not None
    a, b = compute_metrics(ds, record), compute_metrics(ds, loaded)
    for key in ("detection_rate", "correct_diagnosis_rate", "delay_s", "n_false_alarms", "auc"):
        assert a[key] == b[key], key
