"""Scoring on hand-built datasets whose right answers are known by construction."""

import json

import numpy as np
import pytest
from hand_built import RUNS, write_dataset

from drinsgen.evaluate.app import evaluate
from drinsgen.evaluate.metrics import compute_metrics, run_table
from drinsgen.evaluate.stats import wilson_interval
from drinsgen.io.data import DatasetError, open_dataset

def test_every_metric_on_a_known_dataset(tmp_path):
    write_dataset(tmp_path / "ds")
    m = compute_metrics(open_dataset(str(tmp_path / "ds")))
    assert (m["n_runs"], m["n_fault_runs"], m["n_fault_free_runs"]) == (6, 4, 2)
    # first alarm: run 3's first alarm (500 s) precedes its onset (3000 s): a false alarm,
    # and the run is not detected although an alarm is on the right sensor after the onset
    assert m["detection_rate"] == 0.5 and m["missed_detection_rate"] == 0.5
    assert m["correct_diagnosis_rate"] == 0.25
    assert m["isolation_accuracy"] == 0.5  # of runs 0 and 1, run 0 names its sensor
    assert m["hours_fault_free"] == pytest.approx((1000 + 2000 + 1000 + 3000) / 3600 + 2.0)
    # time on test: to the first alarm where it is false (500 s, 2000 s), else the exposure
    on_test = (1000 + 2000 + 1000 + 500 + 3600 + 2000) / 3600
    assert m["hours_on_test"] == pytest.approx(on_test)
    assert m["n_false_alarms"] == 2 and m["false_alarms_per_hour"] == pytest.approx(2 / on_test)
    assert m["delay_s"] == {"mean": 400.0, "median": 400.0, "p90": pytest.approx(480.0), "n": 2}
    assert m["n_undetected"] == 2
    assert m["per_sensor"]["gyro1_x"] == {"runs": 1, "detected": 1, "correct": 1, "delay_s_mean": 500.0}
    assert m["per_sensor"]["acc1_x"]["detected"] == 0
    assert m["table2"]["gyro1_x"]["0.1"] == {"runs": 1, "correct": 1, "delay_s_mean": 500.0, "class": 1}
    assert m["table2"]["acc1_x"]["2000"]["correct"] == 0
    conf = np.array(m["confusion"]["matrix"])
    labels = m["confusion"]["labels"]
    ix = labels.index
    assert conf[ix("gyro1_x"), ix("gyro1_x")] == 1 and conf[ix("acc2_z"), ix("acc2_y")] == 1
    assert conf[ix("gyro2_y"), ix("none")] == 1 and conf[ix("acc1_x"), ix("gyro1_z")] == 1
    assert conf[ix("none"), ix("none")] == 1 and conf[ix("none"), ix("acc1_y")] == 1
    assert conf.sum() == 6
    # truth none: quiet + blamed system 1; system 1: both blamed on 1; system 2: one missed, one on 2
    assert m["system_confusion"]["matrix"] == [[1, 1, 0], [0, 2, 0], [1, 0, 1]]


def test_the_run_table_of_a_known_dataset(tmp_path):
    # RUNS by hand: the labels as stored, the first alarm as the verdicts give it, and the
    # first-alarm protocol; run 3's first alarm (500 s) precedes its onset (3000 s)
    write_dataset(tmp_path / "ds")
    r = run_table(open_dataset(str(tmp_path / "ds")), h_ref=100.0, horizon_s=400.0)
    np.testing.assert_array_equal(r.fault_sensor, [0, 11, 4, 6, -1, -1])
    np.testing.assert_array_equal(r.fault_time_s, [1000.0, 2000.0, 1000.0, 3000.0, np.nan, np.nan])
    np.testing.assert_array_equal(r.fault_class, [1, 1, 2, 2, 0, 0])
    np.testing.assert_array_equal(r.fault, [True, True, True, True, False, False])
    np.testing.assert_array_equal(r.exposure_s, [1000.0, 2000.0, 1000.0, 3000.0, 3600.0, 3600.0])
    np.testing.assert_array_equal(r.alarm, [True, True, False, True, False, True])
    np.testing.assert_array_equal(r.sensor, [0, 10, -1, 2, -1, 7])
    np.testing.assert_array_equal(r.time_s, [1500.0, 2300.0, np.nan, 500.0, np.nan, 2000.0])
    # H = 400 s: run 0's alarm 500 s after its onset is late, run 1's at 300 s detected
    np.testing.assert_array_equal(r.detected, [False, True, False, False, False, False])
    np.testing.assert_array_equal(r.late, [True, False, False, False, False, False])
    np.testing.assert_array_equal(r.false_alarm, [False, False, False, True, False, True])
    np.testing.assert_array_equal(r.delay_s, [np.nan, 300.0, np.nan, np.nan, np.nan, np.nan])
    np.testing.assert_array_equal(r.time_on_test_s, [1000.0, 2000.0, 1000.0, 500.0, 3600.0, 2000.0])
    assert (r.record.name, r.isolates, r.h_ref, r.horizon_s) == ("rnstf_bayes", True, 100.0, 400.0)
    with pytest.raises(AttributeError):
        r.horizon_s = 1.0  # a record, not a mutable table


def test_the_restart_protocol_rearms_after_a_false_alarm(tmp_path):
    write_dataset(tmp_path / "ds")
    rs = compute_metrics(open_dataset(str(tmp_path / "ds")))["restart"]
    # run 3 is detected again (its alarm raised at 3400 s, in the interval ending 3420 s);
    # delays at the interval's end: 1500 − 1000, 2340 − 2000, 3420 − 3000
    assert rs["detection_rate"] == 0.75 and rs["delay_s"]["mean"] == pytest.approx((500 + 340 + 420) / 3)
    assert rs["n_false_alarms"] == 2 and rs["runs_with_false_alarm"] == 2 and rs["alarm_at_onset"] == 0
    # quiet pre-onset time: the 60 s intervals ending before each onset (16, 33, 16, 49, 60,
    # 60 of them), less the one interval in alarm of runs 3 and 5
    quiet_h = (960 + 1980 + 960 + 2940 - 60 + 3600 + 3600 - 60) / 3600
    assert rs["quiet_hours"] == pytest.approx(quiet_h) and rs["arl_false_alarm_h"] == pytest.approx(quiet_h / 2)


def test_time_matched_windows_of_a_known_dataset(tmp_path):
    ds = open_dataset(str(write_dataset(tmp_path / "ds")))
    m = compute_metrics(ds)
    # each fault run's window has the two fault-free runs as negatives; run 5's false alarm
    # (2000 s) is raised inside the windows of runs 0, 1 and 2, not of run 3 (onset 3000 s)
    curve = m["window_curve"]
    assert curve["own_threshold"] == {"tpr": 0.75, "fpr": pytest.approx(1.5 / 4)}
    # at 0.01 per hour (p* = 1 − exp(−0.04) = 3.9 %) only a level above every value qualifies
    fa = m["detection_at_false_alarm_rate"]
    assert fa["target_share"] == pytest.approx(1 - np.exp(-0.04))
    assert (fa["detection_rate"], fa["false_share"], fa["delay_s_mean"]) == (0.0, 0.0, None)
    # at 0.2 per hour (p* = 55 %) the detector's own alarms qualify: 3 of 4, the window delays
    fa = compute_metrics(ds, target_false_alarms_per_hour=0.2)["detection_at_false_alarm_rate"]
    assert fa["detection_rate"] == 0.75 and fa["delay_s_mean"] == pytest.approx(420.0)
    # AUC of the window maxima, each positive against its negatives at weight ½:
    # run 0: 2 vs (0.5, 2) → ¾; run 1 likewise; run 2 (missed): 0.5 vs (0.5, 2) → ¼; run 3: 1
    assert m["auc"] == pytest.approx((0.75 + 0.75 + 0.25 + 1.0) / 4)
    op = m["roc"]["overall"]["operating_point"]
    assert (op["tpr"], op["fpr"]) == (0.75, pytest.approx(0.375))


def test_a_dataset_without_statistics_is_scored_on_its_first_alarms(tmp_path):
    write_dataset(tmp_path / "ds", record=False)
    m = compute_metrics(open_dataset(str(tmp_path / "ds")))
    assert m["detection_rate"] == 0.5 and m["correct_diagnosis_rate"] == 0.25
    assert m["restart"] is None and m["auc"] is None and m["detection_at_false_alarm_rate"]["detection_rate"] is None


@pytest.mark.parametrize("which", ["no_fault_runs", "no_fault_free_runs", "no_detections", "all_detected"])
def test_edge_cases(tmp_path, which):
    runs = {"no_fault_runs": [RUNS[4], RUNS[5]],
            "no_fault_free_runs": RUNS[:4],
            "no_detections": [RUNS[2], RUNS[4]],
            "all_detected": [RUNS[0], RUNS[0], RUNS[4]]}[which]
    write_dataset(tmp_path / "ds", runs)
    m = compute_metrics(open_dataset(str(tmp_path / "ds")))
    json.dumps(m)  # always serialisable
    if which == "no_fault_runs":
        assert m["detection_rate"] is None and m["auc"] is None
        assert m["false_alarms_per_hour"] == pytest.approx(1 / (5600 / 3600))
    if which == "no_fault_free_runs":  # no run is fault-free over any fault run's window
        assert m["n_fault_free_runs"] == 0 and m["hours_fault_free"] > 0  # pre-onset time still counts
        assert m["auc"] is None and m["detection_at_false_alarm_rate"]["detection_rate"] is None
    if which == "no_detections":
        assert m["detection_rate"] == 0.0 and m["delay_s"]["mean"] is None and m["isolation_accuracy"] is None
    if which == "all_detected":
        assert m["detection_rate"] == 1.0 and m["correct_diagnosis_rate"] == 1.0 and m["auc"] == 1.0


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(357, 360)
    assert lo == pytest.approx(0.9758, abs=5e-4) and hi == pytest.approx(0.9972, abs=5e-4)
    assert wilson_interval(0, 0) is None


def test_report_and_figures_render(tmp_path):
    write_dataset(tmp_path / "ds")
    out = tmp_path / "eval"
    evaluate(str(tmp_path / "ds"), str(out))
    report = (out / "report.md").read_text()
    assert "| detection rate (within H) | 50.00 %" in report
    assert "## The paper's Table 2" not in report  # 1 h, no fault design: nothing to compare
    m = json.loads((out / "metrics.json").read_text())
    for key in ("n_runs", "n_fault_runs", "n_fault_free_runs", "hours_fault_free", "detection_rate",
                "missed_detection_rate", "false_alarms_per_hour", "correct_diagnosis_rate",
                "isolation_accuracy", "auc", "delay_s", "per_sensor", "table2", "confusion", "restart",
                "detection_at_false_alarm_rate", "comparisons", "leaderboard"):
        assert key in m
    import matplotlib.image as mpimg
    for name in ("roc", "delay_vs_magnitude", "confusion", "traces", "roc_detectors", "detection_at_fa"):
        img = mpimg.imread(out / "figures" / f"{name}.png")
        assert img.shape[0] > 100 and img.shape[1] > 100


def test_several_datasets_are_compared(tmp_path):
    write_dataset(tmp_path / "sweep" / "a")
    write_dataset(tmp_path / "sweep" / "b", RUNS[:3])  # another configuration (n_trajectories)
    out = tmp_path / "eval"
    res = evaluate(str(tmp_path / "sweep"), str(out), figures=True)
    assert len(res["datasets"]) == 2
    assert "## Comparison across datasets" in (out / "report.md").read_text()
    assert (out / "figures" / "roc_comparison.png").exists()


def test_foreign_file_gives_a_clear_error(tmp_path):
    bad = tmp_path / "shard-00000.h5"
    bad.write_bytes(b"not hdf5 at all")
    with pytest.raises(DatasetError, match=str(bad)):
        evaluate(str(bad), str(tmp_path / "eval"))
