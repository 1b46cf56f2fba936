"""Scoring on hand-built datasets whose right answers are known by construction."""

import json
import os

import numpy as np
import pytest
from conftest import run_config
from drinsgen.evaluate.app import evaluate
from drinsgen.evaluate.metrics import compute_metrics, wilson_interval

from drinsgen.io.data import DatasetError, open_dataset
from drinsgen.io.definitions import Verdicts
from drinsgen.io.storage import ShardWriter
from drinsgen.model.faults import FaultLabels

NAN = np.nan
# run: (true sensor, onset, magnitude, class) and verdicts
RUNS = [
    # sensor onset   mag   cls alarm first first_t post post_s post_t  n  n_pre
    (0,  1000.0, 0.1, 1, True, 0, 1500.0, True, 0, 1500.0, 1, 0),      # correct, 500 s
    (11, 2000.0, 1000.0, 1, True, 10, 2300.0, True, 10, 2300.0, 1, 0),  # detected, wrong sensor
    (4,  1000.0, 0.2, 2, False, -1, NAN, False, -1, NAN, 0, 0),       # missed
    (6,  3000.0, 2000.0, 2, True, 2, 500.0, True, 6, 3400.0, 2, 1),    # false alarm first, then right
    (-1, NAN, NAN, 0, False, -1, NAN, False, -1, NAN, 0, 0),          # fault-free, quiet
    (-1, NAN, NAN, 0, True, 7, 2000.0, False, -1, NAN, 1, 1),         # fault-free, a false alarm
]


def write_dataset(folder, runs=RUNS, shard=0, design=("duration_h=1", "faults=none")):
    rc = run_config(*design, f"n_trajectories={len(runs)}", f"shard={shard}",
                    output_dir=str(folder))
    col = lambda k, t: np.array([r[k] for r in runs], dtype=t)  # noqa: E731
    labels = FaultLabels(col(0, np.int64), col(1, float), col(2, float), col(3, np.int64))
    post = col(7, bool)
    score_post = np.zeros((len(runs), 12))
    score_pre = np.zeros((len(runs), 12))
    for b, r in enumerate(runs):
        if r[7]:
            score_post[b, r[8]] = 150.0 + b
        elif r[0] >= 0:
            score_post[b, r[0]] = 50.0
        score_pre[b, 3] = 300.0 if r[11] else 20.0 + b
    v = Verdicts(col(4, bool), col(5, np.int64), col(6, float), post, col(8, np.int64), col(9, float),
                 col(10, np.int64), col(11, np.int64), score_pre, score_post)
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, f"shard-{shard:05d}.h5")
    w = ShardWriter(path, rc, labels, list(range(len(runs))), np.arange(1, 61) * 60.0, np.ones(9))
    T = 60
    w.write(0, 0, **{"residuals": np.zeros((len(runs), T, 9)), "estimates/theta": np.zeros((len(runs), T, 12)),
                     "diagnosis/d": np.ones((len(runs), T, 12)), "diagnosis/fading": np.ones((len(runs), T))})
    w.finish(v, rc.diagnosis.thresholds)
    return path


def test_every_metric_on_a_known_dataset(tmp_path):
    write_dataset(tmp_path / "ds")
    m = compute_metrics(open_dataset(str(tmp_path / "ds")))
    assert (m["n_runs"], m["n_fault_runs"], m["n_fault_free_runs"]) == (6, 4, 2)
    assert m["detection_rate"] == 0.75 and m["missed_detection_rate"] == 0.25
    assert m["correct_diagnosis_rate"] == 0.25
    assert m["isolation_accuracy"] == pytest.approx(2 / 3)
    hours = (1000 + 2000 + 1000 + 3000) / 3600 + 2.0
    assert m["hours_fault_free"] == pytest.approx(hours)
    assert m["false_alarms_per_hour"] == pytest.approx(2 / hours)
    assert m["delay_s"] == {"mean": 400.0, "median": 400.0, "p90": pytest.approx(480.0), "n": 3}
    assert m["n_undetected"] == 1
    assert m["per_sensor"]["gyro1_x"] == {"runs": 1, "detected": 1, "correct": 1, "delay_s_mean": 500.0}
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


def test_roc_operating_point_equals_the_verdict_rates(tmp_path):
    write_dataset(tmp_path / "ds")
    m = compute_metrics(open_dataset(str(tmp_path / "ds")))
    op = m["roc"]["overall"]["operating_point"]
    assert op["tpr"] == m["detection_rate"]
    assert op["fpr"] == m["runs_with_false_alarm"] / m["n_runs"]
    assert 0.0 <= m["auc"] <= 1.0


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
        assert m["detection_rate"] is None and m["auc"] is None and m["false_alarms_per_hour"] == 0.5
    if which == "no_fault_free_runs":
        assert m["n_fault_free_runs"] == 0 and m["hours_fault_free"] > 0  # pre-onset time still counts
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
    assert "| detection rate | 75.00 %" in report
    assert "## The paper's Table 2" not in report  # 1 h, no fault design: nothing to compare
    m = json.loads((out / "metrics.json").read_text())
    for key in ("n_runs", "n_fault_runs", "n_fault_free_runs", "hours_fault_free", "detection_rate",
                "missed_detection_rate", "false_alarms_per_hour", "correct_diagnosis_rate",
                "isolation_accuracy", "auc", "delay_s", "per_sensor", "table2", "confusion"):
        assert key in m
    import matplotlib.image as mpimg
    for name in ("roc", "delay_vs_magnitude", "confusion", "traces", "false_alarm_budget"):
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
