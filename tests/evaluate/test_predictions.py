"""Predictions files of external detectors: the built-in verdicts written to a file score
exactly as the built-in detector does, and a bad file is refused naming the file and field."""

import json
import os
import re
import subprocess
import sys

import h5py
import numpy as np
import pytest
from hand_built import GRID_S, RUNS, alarm_series, events_of, write_dataset

from drinsgen.evaluate.metrics import compute_metrics, run_table
from drinsgen.evaluate.predictions import PredictionsError, load_predictions, write_predictions
from drinsgen.io.data import open_dataset
from drinsgen.io.definitions import DetectorRecord

NAN = np.nan
#: keys that name the detector or need its operating curve (the primary has none)
OWN = {"detector", "description", "operating_characteristic", "predictions_file", "h_ref"}


def builtin_as_predictions(ds):
    """The primary detector of the hand-built dataset as a user would write it: the first
    alarm, every alarm as an event list (RUNS[3]: a false alarm, then the detection), and
    its statistic on the stored samples, in units of a threshold 100."""
    r = run_table(ds)
    ev = events_of(RUNS)
    sensors = {(0, 1500.0): 0, (1, 2300.0): 10, (3, 500.0): 2, (3, 3400.0): 6, (5, 2000.0): 7}
    events = ([b for b, _ in ev], [t for _, t in ev], [sensors[e] for e in ev])
    return r, events, 100.0 * alarm_series(ev, len(RUNS))


@pytest.fixture
def ds(tmp_path):
    write_dataset(tmp_path / "ds")
    return open_dataset(str(tmp_path / "ds"))


def _metrics(ds, path):
    pred = load_predictions(path, ds)
    return {k: v for k, v in compute_metrics(ds, pred.record, pred.threshold).items() if k not in OWN}


@pytest.mark.parametrize("ext", [".h5", ".hdf5", ".npz", ".csv"])
def test_builtin_verdicts_as_a_file_score_exactly_as_the_builtin(ds, tmp_path, ext):
    r, events, score = builtin_as_predictions(ds)
    path = str(tmp_path / f"mine{ext}")
    write_predictions(path, ds, r.alarm, r.sensor, r.time_s, score=score,
                      score_time_s=GRID_S, events=events, threshold=100.0)
    pred = load_predictions(path, ds)
    assert pred.record.name == "mine" and pred.record.isolates and pred.threshold == 100.0
    builtin = compute_metrics(ds)
    mine = compute_metrics(ds, pred.record, pred.threshold)
    assert {k: v for k, v in mine.items() if k not in OWN} == {k: v for k, v in builtin.items() if k not in OWN}
    assert builtin["detection_rate"] == 0.5 and builtin["restart"]["detection_rate"] == 0.75
    # the statistic gives an operating curve the hand-built record has none of
    oc = mine["operating_characteristic"]
    assert builtin["operating_characteristic"] is None and len(oc["levels"]) == 61
    assert oc["detection_fraction"][oc["levels"].index(1.0)] == 0.5


def test_one_alarm_per_run_scores_the_same_in_every_format_with_or_without_events(ds, tmp_path):
    """The first alarms alone: HDF5, npz and CSV, each with the alarms repeated as events and
    without, give the same metrics (which field decides: the score, else the events, else
    the first alarms; here all say the same)."""
    r, _, _ = builtin_as_predictions(ds)
    b = np.flatnonzero(r.alarm)
    one = (b, r.time_s[b], r.sensor[b])
    results = []
    for ext in (".h5", ".npz", ".csv"):
        for events in (None, one):
            path = str(tmp_path / f"first_{ext[1:]}_{'events' if events else 'plain'}{ext}")
            write_predictions(path, ds, r.alarm, r.sensor, r.time_s, events=events,
                              detector="first")
            results.append(_metrics(ds, path))
    for m in results[1:]:
        assert m == results[0]
    m = results[0]
    # RUNS[3]'s first alarm (500 s) precedes its onset (3000 s): a false alarm, not detected,
    # and with no later alarm declared, not detected on restart either
    assert (m["detection_rate"], m["n_false_alarms"], m["restart"]["detection_rate"]) == (0.5, 2, 0.5)
    assert m["restart"]["n_false_alarms"] == 2 and m["auc"] is not None
    assert m["detection_at_false_alarm_rate"]["detection_rate"] == 0.0  # run 5's alarm in 3 of 4 windows


def test_an_alarm_raised_before_the_onset_and_held_across_it_is_never_a_detection(ds, tmp_path):
    """A statistic over its threshold from before the onset to after it: the built-in
    tracker's record and the same alarms as a file (their rises as events, the statistic as
    the score) agree, and neither protocol counts it as a detection."""
    import torch

    from drinsgen.detection import AlarmTracker
    t = GRID_S  # onsets 1000, 2000, 1000, 3000 s
    on = np.zeros((len(RUNS), len(t)), bool)
    blamed = np.full(on.shape, -1)
    for b, lo, hi, sensor in [(0, 600, 3600, 0),     # raised before the onset, on across it
                              (1, 2400, 3000, 10),   # raised after the onset
                              (3, 500, 800, 2), (3, 2700, 3600, 6),  # a false alarm; another on across
                              (5, 1200, 1500, 7)]:   # fault-free, a false alarm
        k = (t >= lo) & (t <= hi)
        on[b, k], blamed[b, k] = True, sensor
    tracker = AlarmTracker(ds.labels["fault_time_s"], grid_s=t)
    stat = np.where(on, 2.0, 0.5)
    tracker.update(torch.from_numpy(stat), torch.from_numpy(blamed), torch.from_numpy(t))
    builtin = DetectorRecord("tracked", tracker.verdicts(), None, True, "", tracker.statistic_max())
    rising = on & ~np.concatenate([np.zeros((len(RUNS), 1), bool), on[:, :-1]], 1)
    b, k = np.nonzero(rising)
    v = builtin.verdicts
    path = str(tmp_path / "latched.h5")
    write_predictions(path, ds, v.alarm, v.sensor, v.time_s, score=stat, score_time_s=t,
                      events=(b, t[k], blamed[b, k]), detector="tracked")
    mine = _metrics(ds, path)
    ref = {k: v for k, v in compute_metrics(ds, builtin).items() if k not in OWN}
    assert mine == ref
    # only run 1 is detected (first alarm and restart); runs 0 and 3 are false alarms
    assert ref["detection_rate"] == 0.25 and ref["restart"]["detection_rate"] == 0.25
    assert ref["restart"]["alarm_at_onset"] == 2 and ref["restart"]["n_false_alarms"] == 4
    assert ref["n_false_alarms"] == 3  # runs 0, 3 and 5 alarm first before their onsets


def test_a_file_whose_events_contradict_its_score_is_refused(ds, tmp_path):
    r, events, score = builtin_as_predictions(ds)
    score[0] = 50.0  # run 0's statistic never over its threshold, but it has an alarm
    path = str(tmp_path / "contradicts.npz")
    write_predictions(path, ds, r.alarm, r.sensor, r.time_s, score=score,
                      score_time_s=GRID_S, events=events, threshold=100.0)
    with pytest.raises(PredictionsError, match="trajectory_index 0: alarm is true but its score never exceeds"):
        load_predictions(path, ds)
    r, events, score = builtin_as_predictions(ds)
    score[3, 56] = 50.0  # run 3's second alarm (3400 s) where its statistic is under the threshold
    write_predictions(path, ds, r.alarm, r.sensor, r.time_s, score=score,
                      score_time_s=GRID_S, events=events, threshold=100.0)
    with pytest.raises(PredictionsError, match="events: trajectory_index 3: an event at 3400 s"):
        load_predictions(path, ds)


def test_a_detection_only_file_is_recognised(ds, tmp_path):
    r, _, _ = builtin_as_predictions(ds)
    path = str(tmp_path / "anomaly.npz")
    write_predictions(path, ds, r.alarm, np.full(len(RUNS), -1), r.time_s)
    pred = load_predictions(path, ds)
    assert not pred.record.isolates  # no alarm names a sensor
    assert compute_metrics(ds, pred.record)["isolation_accuracy"] is None


# --- strict validation ----------------------------------------------------------------

def _good(ds):
    alarm = np.array([run[4] for run in RUNS])
    return {"trajectory_index": np.arange(len(RUNS)), "alarm": alarm,
            "sensor": np.array([run[5] for run in RUNS]), "time_s": np.array([run[6] for run in RUNS]),
            "score": np.array([[0, 2, 2], [0, 0, 2], [0, 0, 0], [0, 2, 2], [0, 0, 0], [0, 0, 2]], float),
            "score_time_s": np.array([0.0, 1800.0, 3600.0])}, \
        {"config_hash": str(ds.attrs["config_hash"])}


def _write_h5(path, fields, attrs):
    with h5py.File(path, "w") as f:
        for k, v in fields.items():
            f.create_dataset(k, data=v)
        f.attrs.update(attrs)


def _set(key, value):
    def change(fields, attrs):
        fields[key] = value
    return change


def _drop(key):
    def change(fields, attrs):
        fields.pop(key, None)
        attrs.pop(key, None)
    return change


def _events(t0):
    def change(fields, attrs):
        fields["events/trajectory_index"] = np.array([0, 1, 3, 5])
        fields["events/time_s"] = np.array([t0, 2300.0, 500.0, 2000.0])
        fields["events/sensor"] = np.array([0, 10, 2, 7])
    return change


def _subset(rows):
    def change(fields, attrs):
        for k in ("trajectory_index", "alarm", "sensor", "time_s", "score"):
            fields[k] = fields[k][rows]
    return change


BAD = {
    "missing field": (_drop("alarm"), "alarm: missing"),
    "missing config hash": (_drop("config_hash"), "config_hash: missing"),
    "wrong shape": (_set("sensor", np.zeros(5, int)), r"sensor: shape \(5,\)"),
    "2-D alarm": (_set("alarm", np.zeros((6, 2), bool)), r"alarm: shape \(6, 2\); expected 1"),
    "wrong dtype": (_set("alarm", np.full(6, 0.5)), "alarm: dtype float64"),
    "text times": (_set("time_s", np.array([b"soon"] * 6)), "time_s: dtype"),
    "NaN time of an alarm": (_set("time_s", np.array([NAN, 2300.0, NAN, 500.0, NAN, 2000.0])),
                             r"time_s: NaN or infinite \(trajectory_index 0\)"),
    "sensor out of range": (_set("sensor", np.array([0, 12, -1, 2, -1, 7])), "sensor: 12"),
    "unknown sensor name": (_set("sensor", np.array([b"gyro3_x"] * 6)), "sensor: unknown sensor 'gyro3_x'"),
    "time after the end": (_set("time_s", np.array([1500.0, 4000.0, NAN, 500.0, NAN, 2000.0])),
                           r"time_s: 4000 s \(trajectory_index 1\) outside the run \[0, 3600\] s"),
    "negative time": (_set("time_s", np.array([-1.0, 2300.0, NAN, 500.0, NAN, 2000.0])), "time_s: -1 s"),
    "missing trajectory": (_subset([0, 2, 3, 4, 5]), "trajectory_index: 1 of the dataset's 6 trajectories missing"),
    "duplicate trajectory": (_set("trajectory_index", np.array([0, 0, 2, 3, 4, 5])),
                             "trajectory_index: 0 appears 2 times"),
    "foreign trajectory": (_set("trajectory_index", np.array([0, 1, 2, 3, 4, 99])),
                           "trajectory_index: 99 is not in"),
    "another dataset": (_set("config_hash", "deadbeef"), "config_hash 'deadbeef' is of another dataset"),
    "score shape": (_set("score", np.ones((6, 2))), r"score: shape \(6, 2\); expected \(6, 3\)"),
    "infinite score": (_set("score", np.full((6, 3), np.inf)), "score: infinite values"),
    "score without times": (_drop("score_time_s"), "score_time_s: missing"),
    "score times descending": (_set("score_time_s", np.array([0.0, 2000.0, 1000.0])),
                               "score_time_s: must be finite and strictly ascending"),
    "score time outside": (_set("score_time_s", np.array([0.0, 1800.0, 7200.0])), "score_time_s: 7200 s"),
    "bad threshold": (_set("threshold", -1.0), "threshold: -1.0; must be a positive number"),
    "score without samples": (lambda f, a: f.update({"score": np.ones((6, 0)), "score_time_s": np.zeros(0)}),
                              "score_time_s: no sample times"),
    "sensor as bools": (_set("sensor", np.zeros(6, bool)), "sensor: dtype bool"),
    "isolates not a bool": (lambda f, a: a.update({"isolates": 5}),
                            r"isolates: 5; allowed: true, false \(or 1, 0\)"),
    "first event disagrees": (_events(1400.0), "events: the first event of trajectory_index 0"),
    "event list incomplete": (lambda f, a: f.update({"events/time_s": np.array([1500.0])}),
                              "events/trajectory_index: missing"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_file_is_refused_naming_the_field(ds, tmp_path, case):
    change, message = BAD[case]
    fields, attrs = _good(ds)
    if case == "first event disagrees":
        _events(1500.0)(fields, attrs)  # a consistent list, then its first event moved
    change(fields, attrs)
    for k in ("config_hash", "threshold"):
        if k in fields:
            attrs[k] = fields.pop(k)
    path = tmp_path / "bad.h5"
    _write_h5(path, fields, attrs)
    with pytest.raises(PredictionsError, match=re.escape(str(path)) + ": " + message):
        load_predictions(str(path), ds)


@pytest.mark.parametrize("name, content, message", [
    ("p.txt", b"whatever", "unknown extension '.txt'; allowed: .h5, .hdf5, .npz, .csv"),
    ("p.h5", b"not hdf5", "not a readable HDF5 file"),
    ("p.npz", b"not a zip", "not a readable .npz file"),
    ("p.csv", b"# config_hash: HASH\ntrajectory_index,alarm,time_s\n0,true,1.0\n", "sensor: missing from the header"),
    ("p.csv", b"# config_hash: HASH\ntrajectory_index,alarm,sensor,time_s\n0,maybe,,\n",
     "alarm: 'maybe' at line 3; allowed: true, false, 1, 0"),
    ("p.csv", b"# config_hash: HASH\ntrajectory_index,alarm,sensor,time_s\n0,true,gyro3_x,1.0\n",
     "sensor: 'gyro3_x' at line 3"),
    ("p.csv", b"# config_hash: HASH\ntrajectory_index,alarm,sensor,time_s\n0,true,acc1_x,soon\n",
     "time_s: 'soon' at line 3; must be a number"),
    ("p.csv", b"# config_hash: HASH\ntrajectory_index,alarm,sensor,time_s\n# threshold: 50\n0,true,acc1_x,1.0\n",
     "threshold: '# threshold: …' at line 3, after the table started"),
])
def test_unreadable_files_are_refused(ds, tmp_path, name, content, message):
    path = tmp_path / name
    path.write_bytes(content.replace(b"HASH", str(ds.attrs["config_hash"]).encode()))
    with pytest.raises(PredictionsError, match=re.escape(f"{path}: {message}")):
        load_predictions(str(path), ds)


def test_a_csv_may_name_sensors_and_leave_fields_empty(ds, tmp_path):
    path = tmp_path / "hand.csv"
    # RUNS' first alarms, in another row order, sensors by name or index, no-alarm fields empty
    path.write_text(f"# config_hash: {ds.attrs['config_hash']}\n# detector: by_hand\n"
                    "trajectory_index,alarm,sensor,time_s\n"
                    "5,true,7,2000\n0,TRUE,gyro1_x,1500.0\n1,1,acc2_y,2300\n2,false,,\n"
                    "3,true,gyro1_z,500\n\n4,0,none,nan\n")
    rec = load_predictions(str(path), ds).record
    assert rec.name == "by_hand" and rec.isolates
    assert rec.verdicts.sensor.tolist() == [0, 10, -1, 2, -1, 7]
    assert rec.verdicts.n_alarms_pre_onset.tolist() == [0, 0, 0, 1, 0, 1]


def test_the_command_takes_a_list_of_files_and_refuses_a_bad_one_in_one_line(ds, tmp_path):
    r, events, score = builtin_as_predictions(ds)
    a = write_predictions(str(tmp_path / "a.h5"), ds, r.alarm, r.sensor, r.time_s,
                          score=score, score_time_s=GRID_S, events=events, threshold=100.0)
    b = write_predictions(str(tmp_path / "b.csv"), ds, r.alarm, np.full(6, -1), r.time_s)
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    run = lambda *args: subprocess.run(  # noqa: E731
        [sys.executable, "-m", "drinsgen.evaluate", f"hydra.run.dir={tmp_path / 'hy'}",
         f"dataset={tmp_path / 'ds'}", f"output_dir={tmp_path / 'ev'}", "figures=false", *args],
        capture_output=True, text=True, env=env, timeout=120)
    ok = run(f"predictions=[{a},{b}]")
    assert ok.returncode == 0, ok.stderr
    board = json.loads((tmp_path / "ev" / "metrics.json").read_text())["leaderboard"]
    # "a" is the built-in detector written as a file: equal in every key, it shares rank 1
    # (and comes first by name); "b" has the same alarms but names no sensor
    assert [w["detector"] for w in board] == ["a", "rnstf_bayes", "b"]
    assert [w["rank"] for w in board] == [1, 1, None] and board[2]["isolates"] is False
    bad = tmp_path / "c.h5"
    _write_h5(bad, {"trajectory_index": np.arange(6)}, {"config_hash": str(ds.attrs["config_hash"])})
    err = run(f"predictions={bad}")
    assert err.returncode == 2 and "Traceback" not in err.stderr
    assert err.stderr.strip().splitlines() == [f"drinseval: {bad}: alarm: missing; required: "
                                               "trajectory_index, alarm, sensor, time_s"]
