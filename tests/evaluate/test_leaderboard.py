"""Scoring hand-built detector records: detection-only methods blame no system, the
leaderboard ranks detectors by paired tests on the same runs (a clock or an alarm at t = 0
never tops it, an oracle does, with or without a score), and the operating characteristic
of a hand-built curve is what the formula gives."""

import json

import h5py
import numpy as np
import pytest
from hand_built import GRID_S, RUNS, alarm_series, many_runs, table_of, write_dataset

from drinsgen.evaluate.app import evaluate
from drinsgen.evaluate.leaderboard import leaderboard
from drinsgen.evaluate.metrics import compute_metrics, primary_record
from drinsgen.evaluate.predictions import write_predictions
from drinsgen.io.data import open_dataset
from drinsgen.io.definitions import DetectorRecord, OperatingCurve, Verdicts
from drinsgen.io.storage import write_detector

NAN = np.nan
B = len(RUNS)
#: RUNS' onsets and, per run, the pre-onset exposure (s): the onset, or the 3600 s run
ONSET = np.array([r[1] for r in RUNS])
EXPOSURE_S = np.array([1000.0, 2000.0, 1000.0, 3000.0, 3600.0, 3600.0])


@pytest.fixture
def ds(tmp_path):
    write_dataset(tmp_path / "ds")
    return open_dataset(str(tmp_path / "ds"))


def record(name, *, sensor=None, post_sensor=None, score_pre=None, score_post=None, isolates=True, curve=None,
           detect_all=False):
    """RUNS' verdicts as a record, with the sensors, scores and detections replaced as asked."""
    col = lambda k, t: np.array([r[k] for r in RUNS], dtype=t)  # noqa: E731
    alarm, first, first_t = col(4, bool), col(5, np.int64), col(6, float)
    post, post_s, post_t = col(7, bool), col(8, np.int64), col(9, float)
    n, n_pre = col(10, np.int64), col(11, np.int64)
    if detect_all:  # every fault run detected at onset + 100 s on its own sensor, no false alarm
        fault = col(0, np.int64) >= 0
        alarm, post = fault.copy(), fault.copy()
        first = post_s = np.where(fault, col(0, np.int64), -1)
        first_t = post_t = np.where(fault, ONSET + 100.0, NAN)
        n, n_pre = fault.astype(np.int64), np.zeros(B, np.int64)
    if sensor is not None:
        first = np.where(alarm, sensor, -1)
    if post_sensor is not None:
        post_s = np.where(post, post_sensor, -1)
    v = Verdicts(alarm, first, first_t, post, post_s, post_t, n, n_pre,
                 np.full(B, 0.5) if score_pre is None else np.asarray(score_pre, float),
                 np.full(B, 2.0) if score_post is None else np.asarray(score_post, float))
    events = [(b, t) for b in range(B) for t in {first_t[b], post_t[b]} if np.isfinite(t)]
    return DetectorRecord(name, v, curve, isolates, f"hand-built {name}", alarm_series(events, B))


# --- detection and isolation scored separately ---------------------------------------

def test_a_detection_only_detector_is_detected_not_isolated_and_blames_no_system(ds, tmp_path):
    rec = record("anomaly", sensor=np.full(B, -1), post_sensor=np.full(B, -1), isolates=False)
    m = compute_metrics(ds, rec)
    assert m["detection_rate"] == 0.5 and m["n_false_alarms"] == 2  # as the built-in: same alarms
    assert m["isolation_accuracy"] is None and m["correct_diagnosis_rate"] is None and m["n_correct"] is None
    assert m["ci95"]["isolation_accuracy"] is None and m["table2"] == {}
    assert m["per_sensor"]["gyro1_x"]["correct"] is None
    sc = m["system_confusion"]
    assert sc["column_labels"] == ["none", "system 1", "system 2", "alarm, no sensor"]
    # truth none: quiet, false alarm; system 1: runs 0 and 3 alarm; system 2: run 2 missed, run 1 alarms
    assert sc["matrix"] == [[1, 0, 0, 1], [0, 0, 0, 2], [1, 0, 0, 1]]
    conf = np.array(m["confusion"]["matrix"])
    assert conf.shape == (13, 14) and conf[:, 13].sum() == 4 and conf[:, :12].sum() == 0
    assert m["isolates"] is False
    from drinsgen.evaluate.report import headline, leaderboard_markdown
    m["leaderboard"], m["detectors"] = leaderboard({"anomaly": m}), {"anomaly": m}
    text = "\n".join(headline(m) + leaderboard_markdown(m))
    assert "correct diagnosis n/a (detection only)" in text and "isolation accuracy n/a (detection only)" in text
    assert "| 1 | – | `anomaly` |" in text  # first (and only) by detection; no rank by diagnosis


def test_an_unisolated_alarm_of_an_isolating_detector_is_not_blamed_on_system_1(ds):
    sensor = np.array([run[5] for run in RUNS])
    sensor[5] = -1  # the fault-free run's false alarm names no sensor
    m = compute_metrics(ds, record("partly", sensor=sensor))
    assert m["system_confusion"]["matrix"] == [[1, 0, 0, 1], [0, 2, 0, 0], [1, 0, 1, 0]]
    assert m["isolation_accuracy"] == 0.5  # isolation still scored


def test_the_primary_keeps_its_matrices(ds):
    m = compute_metrics(ds)
    assert m["system_confusion"]["column_labels"] == ["none", "system 1", "system 2"]
    assert np.array(m["confusion"]["matrix"]).shape == (13, 13)
    assert primary_record(ds).name == "rnstf_bayes"


# --- the leaderboard's order --------------------------------------------------------

def _board(tmp_path, write):
    """The leaderboard of ``many_runs()``'s built-in and the predictions files ``write``
    makes (a dict name → (alarm, sensor, time_s, kwargs of write_predictions))."""
    folder = tmp_path / "many"
    write_dataset(folder, many_runs())
    ds = open_dataset(str(folder))
    files = [write_predictions(str(tmp_path / f"{name}{kw.pop('ext', '.npz')}"), ds, alarm, sensor, t, detector=name,
                               **kw)
             for name, (alarm, sensor, t, kw) in write(ds).items()]
    res = evaluate(str(folder), str(tmp_path / "eval"), figures=False, predictions=files)
    return res["leaderboard"], json.loads((tmp_path / "eval" / "metrics.json").read_text())


def _oracles(ds):
    """Alarms 1 s after each onset on the true sensor, as the run table of ``ds`` gives them:
    with and without a score, on every fault run and on every other one, a clock (no alarm,
    a score growing with time), an alarm at t = 0 on every run."""
    lab = ds.labels
    sensor = lab["fault_sensor"].astype(int)
    fault = sensor >= 0
    onset = lab["fault_time_s"].astype(float)
    t = np.where(fault, onset + 1.0, NAN)
    after = np.where(fault[:, None] & (GRID_S[None, :] >= onset[:, None] + 1.0), 2.0, 0.0)
    half = fault & (np.cumsum(fault) % 2 == 0)
    Bm = len(sensor)
    return {
        "oracle": (fault, sensor, t, {"ext": ".csv"}),
        "oracle_scored": (fault, sensor, t, {"score": after, "score_time_s": GRID_S, "ext": ".h5"}),
        "half_oracle": (half, np.where(half, sensor, -1), np.where(half, t, NAN), {}),
        "clock": (np.zeros(Bm, bool), np.full(Bm, -1), np.full(Bm, NAN),
                  {"score": np.broadcast_to(0.5 * GRID_S / 3600.0, (Bm, len(GRID_S))), "score_time_s": GRID_S}),
        "at_zero": (np.ones(Bm, bool), np.zeros(Bm, int), np.zeros(Bm), {}),
    }


def test_an_oracle_ranks_first_and_a_clock_or_an_alarm_at_zero_never_above_a_detector(tmp_path):
    rows, m = _board(tmp_path, _oracles)
    order = [w["detector"] for w in rows]
    by = {w["detector"]: w for w in rows}
    # the two oracles (with and without a score) at rank 1, first, every fault run in time
    assert set(order[:2]) == {"oracle", "oracle_scored"}
    for name in ("oracle", "oracle_scored"):
        w = by[name]
        assert (w["detection_rank"], w["rank"], w["detection_rate_at_fa"], w["correct_diagnosis_rate"]) == (1, 1, 1.0, 1.0)
    # the half-oracle gets exactly half, in every protocol
    h = m["detectors"]["half_oracle"]
    assert (h["detection_rate"], h["correct_diagnosis_rate"], h["detection_at_false_alarm_rate"]["detection_rate"],
            h["restart"]["detection_rate"]) == (0.5, 0.5, 0.5, 0.5)
    # the clock: AUC ½ on time-matched windows, its detection at the matched rate at most
    # the false-alarm share, below every detector that detects, never ranked above one
    c = by["clock"]
    assert 0.4 <= c["auc"] <= 0.6 and c["detection_rate_at_fa"] <= m["detectors"]["clock"][
        "detection_at_false_alarm_rate"]["target_share"]
    detecting = ["oracle", "oracle_scored", "half_oracle", "rnstf_bayes"]
    for name in detecting:
        assert order.index(name) < order.index("clock") and by[name]["detection_rank"] < c["detection_rank"]
        assert name in c["beaten_by"]
    # an alarm at t = 0 on every run: a false alarm on every run, no detection: last
    z = by["at_zero"]
    assert order[-1] == "at_zero" and z["detection_rank"] == max(w["detection_rank"] for w in rows)
    assert z["rank"] == max(w["rank"] for w in rows if w["rank"] is not None)
    assert m["detectors"]["at_zero"]["runs_with_false_alarm"] == 72 and z["detection_rate"] == 0.0
    assert z["restart_detection_rate"] == 0.0
    # the pairs are in metrics.json with their Holm-adjusted p-values
    comp = m["comparisons"]
    assert comp["n_pairs"] == 15 and comp["correction"] == "Holm"
    pair = next(p for p in comp["pairs"] if {p["a"], p["b"]} == {"oracle", "half_oracle"})
    assert pair["detection_at_fa"]["b_only" if pair["a"] == "half_oracle" else "a_only"] == 24
    assert pair["detection_at_fa"]["p_holm"] < 0.05 and pair["correct_diagnosis"]["p_value"] < 1e-6
    twins = next(p for p in comp["pairs"] if {p["a"], p["b"]} == {"oracle", "oracle_scored"})
    assert twins["detection_at_fa"]["p_value"] == 1.0 and twins["bootstrap_detection"]["difference"] == 0.0


def test_detectors_that_do_not_differ_share_a_rank(ds):
    """Without significant differences (6 runs cannot give one) every rank is 1; the table
    is then ordered by the point estimates."""
    fault = np.array([r[0] >= 0 for r in RUNS])
    base = compute_metrics(ds, record("base", detect_all=True))
    slow = compute_metrics(ds, record("slow"))
    rows = leaderboard({"slow": slow, "base": base})
    assert [(w["detector"], w["rank"], w["detection_rank"]) for w in rows] == [("base", 1, 1), ("slow", 1, 1)]
    assert base["correct_diagnosis_rate"] == 1.0 and fault.sum() == 4
    json.dumps(rows)


# --- the operating characteristic of a hand-built curve ----------------------------

LEVELS = np.array([0.5, 1.0, 2.0])
#: first passages (s): before the onset, at level 0.5 runs 3, 4, 5 alarm, at 1 runs 3 and 5, at 2 none
PRE = np.array([[NAN] * 3, [NAN] * 3, [NAN] * 3, [500.0, 500.0, NAN], [100.0, NAN, NAN], [2000.0, 2000.0, NAN]])
POST = np.array([[1100.0, 1500.0, 1800.0], [2100.0, 2300.0, NAN], [1500.0, NAN, NAN], [3100.0, 3400.0, NAN],
                 [NAN] * 3, [NAN] * 3])


def test_arl_and_delay_of_a_hand_built_curve(ds):
    m = compute_metrics(ds, record("curved", curve=OperatingCurve(LEVELS, PRE, POST)))
    oc = m["operating_characteristic"]
    hours = EXPOSURE_S.sum() / 3600.0
    assert oc["exposure_h"] == pytest.approx(hours)
    assert oc["runs_with_pre_onset_alarm"] == [3, 2, 0]
    # Σ min(τ_pre, exposure) / #alarms: (1000 + 2000 + 1000 + 500 + 100 + 2000) / 3, then with
    # run 4 censored at 3600 s: (1000 + 2000 + 1000 + 500 + 3600 + 2000) / 2; none alarms at 2
    assert oc["arl_false_alarm_h"][0] == pytest.approx(6600.0 / 3 / 3600.0)
    assert oc["arl_false_alarm_h"][1] == pytest.approx(10100.0 / 2 / 3600.0)
    assert oc["arl_false_alarm_h"][2] is None
    # delays τ_post − onset over the runs with no earlier passage (run 3 passes before its
    # onset at levels 0.5 and 1): (100, 100, 500), (500, 300), (800)
    assert oc["mean_delay_s"] == pytest.approx([700.0 / 3, 400.0, 800.0])
    assert oc["detection_fraction"] == [0.75, 0.5, 0.25]
    # the false-alarm rate 1 / ARL: alarms over the time on test before them
    assert oc["false_alarms_per_hour"] == pytest.approx([3 / (6600.0 / 3600), 2 / (10100.0 / 3600), 0.0])


def test_per_fault_kind_and_magnitude_bin(ds, tmp_path):
    m = compute_metrics(ds)
    assert list(m["per_fault_kind"]) == ["step"] and m["per_fault_kind"]["step"]["runs"] == 4
    gyro, acc = m["per_magnitude_bin"]["gyro"], m["per_magnitude_bin"]["acc"]
    # 0.1 and 0.2 °/h, 1000 and 2000 µg: two log-spaced bins each, split at the geometric mean
    mid = (0.1 * 0.2) ** 0.5
    assert [b["lo"] for b in gyro] == pytest.approx([0.1, mid]) and [b["hi"] for b in gyro] == pytest.approx([mid, 0.2])
    assert [b["detection_rate"] for b in gyro] == [1.0, 0.0] and [b["runs"] for b in acc] == [1, 1]
    # run 3 (2000 µg) alarmed before its onset: not detected, no delay
    assert acc[1]["unit"] == "µg" and acc[1]["detection_rate"] == 0.0 and acc[1]["delay_s"]["mean"] is None
    # each run's kind is /labels/fault_kind (B,) (a shard before data version 6 has only the
    # design's kind, as an attribute)
    with h5py.File(ds.paths[0], "a") as f:
        del f["labels/fault_kind"]
        f["labels"].create_dataset("fault_kind", data=np.array([b"step", b"ramp", b"ramp", b"step", b"", b""]))
    kinds = compute_metrics(open_dataset(ds.paths[0]))["per_fault_kind"]
    assert {k: v["runs"] for k, v in kinds.items()} == {"ramp": 2, "step": 2}
    assert kinds["ramp"]["detection_rate"] == 0.5 and kinds["step"]["correct_diagnosis_rate"] == 0.5


def _gyro_table(sensor, magnitude, correct):
    """The table of fault runs at 1 h whose first alarm, at 1 h + 100 s, names the faulty
    sensor exactly where ``correct`` (elsewhere no alarm)."""
    from drinsgen.evaluate.protocol import Runs
    n = len(sensor)
    time_s = np.where(correct, 3700.0, NAN)
    alarm_sensor = np.where(correct, sensor, -1)
    v = Verdicts(correct, alarm_sensor, time_s, correct, alarm_sensor, time_s, correct.astype(int),
                 np.zeros(n, int), np.zeros(n), np.where(correct, 2.0, 0.5))
    runs = Runs(np.full(n, 3600.0), np.ones(n, bool), np.array([3600.0, 7200.0]), 7200.0, np.arange(n))
    return table_of(runs, sensor, magnitude, v)


def test_detectability_recovers_the_magnitude_at_fifty_percent():
    # 2000 gyro runs, log-uniform magnitudes over [0.005, 0.3] °/h, correct with probability
    # σ(4 (log10|m| − log10 0.05)): the fit's m50 is 0.05 °/h; below 20 runs, no fit
    from drinsgen.evaluate.metrics import detectability
    rng = np.random.default_rng(0)
    n = 2000
    mag = 10 ** rng.uniform(np.log10(0.005), np.log10(0.3), n)
    ok = rng.random(n) < 1 / (1 + np.exp(-4 * (np.log10(mag) - np.log10(0.05))))
    sensor = rng.integers(0, 6, n)
    mag = mag * np.where(rng.random(n) < 0.5, -1, 1)
    r = _gyro_table(sensor, mag, ok)
    kinds = np.array(["step"] * n, dtype=object)
    fit = detectability(r, np.ones(n, bool), kinds)
    assert [f["kind"] for f in fit["gyro"]] == ["all", "step"] and "acc" not in fit
    assert fit["gyro"][0]["magnitude_50"] == pytest.approx(0.05, rel=0.1)
    assert fit["gyro"][0]["slope_per_decade"] == pytest.approx(4.0, rel=0.2)
    few = detectability(_gyro_table(sensor[:10], mag[:10], ok[:10]), np.ones(10, bool), kinds[:10])
    assert few == {}
    every = _gyro_table(sensor, mag, np.ones(n, bool))
    assert detectability(every, np.ones(n, bool), kinds)["gyro"][0]["note"] == "all succeed"


# --- end to end: stored detectors, a predictions file, one leaderboard ---------------

def test_drinseval_ranks_stored_detectors_and_predictions(ds, tmp_path, capsys):
    fault = np.array([r[0] >= 0 for r in RUNS])
    with h5py.File(ds.paths[0], "a") as f:
        del f["detectors/rnstf_bayes"]  # the hand-built primary, replaced by one with a curve
        write_detector(f, record("rnstf_bayes", curve=OperatingCurve(LEVELS, PRE, POST)))
        write_detector(f, record("residual_chi2", isolates=False, sensor=np.full(B, -1),
                                 post_sensor=np.full(B, -1)))
    ds = open_dataset(ds.paths[0])
    assert ds.detector_names == ["residual_chi2", "rnstf_bayes"]
    exact = write_predictions(str(tmp_path / "exact.npz"), ds, fault, np.array([r[0] for r in RUNS]),
                              np.where(fault, ONSET + 100.0, NAN), detector="exact",
                              score=np.where(fault[:, None], [0.0, 3.0], [0.0, 0.0]), score_time_s=[0.0, 3600.0])
    out = tmp_path / "eval"
    res = evaluate(str(tmp_path / "ds"), str(out), predictions=exact)
    m = json.loads((out / "metrics.json").read_text())
    assert m["detection_rate"] == 0.5 and m["system_confusion"]["matrix"] == [[1, 1, 0], [0, 2, 0], [1, 0, 1]]
    assert [w["detector"] for w in m["leaderboard"]] == ["exact", "rnstf_bayes", "residual_chi2"]
    assert set(m["detectors"]) == {"exact", "rnstf_bayes", "residual_chi2"}
    assert m["detectors"]["rnstf_bayes"]["operating_characteristic"]["mean_delay_s"] == pytest.approx([700 / 3, 400, 800])
    assert m["detectors"]["exact"]["predictions_file"] == exact and res["leaderboard"] == m["leaderboard"]
    # 4 fault runs cannot make a difference significant: one rank, ordered by the detection
    # at the matched false-alarm rate (the built-ins' false alarm at 2000 s is in 3 of 4
    # windows: at 0.01 per hour they detect nothing)
    assert [w["detection_rank"] for w in m["leaderboard"]] == [1, 1, 1]
    assert [w["detection_rate_at_fa"] for w in m["leaderboard"]] == [1.0, 0.0, 0.0]
    assert "leaderboard: 1 exact (detection at FA 100.00 %), 1 rnstf_bayes" in capsys.readouterr().out
    report = (out / "report.md").read_text()
    assert "## Leaderboard" in report and "| 1 | 1 | `exact` |" in report
    assert "n/a (detection only)" in report
    # the hand-built curve tabulated at its levels nearest 1, 2, 5, 10: ARL 10100 s / 2 = 1.40 h, then ∞
    assert "| `rnstf_bayes` | 1 | 1.4 | 400.0 | 50.00 % |" in report
    assert "| `rnstf_bayes` | 2 | ∞ | 800.0 | 25.00 % |" in report
    import matplotlib.image as mpimg
    for name in ("roc_detectors", "arl_delay", "delay_by_magnitude_detectors"):
        assert mpimg.imread(out / "figures" / f"{name}.png").shape[0] > 100


def test_predictions_find_their_dataset_in_a_sweep(tmp_path):
    write_dataset(tmp_path / "sweep" / "a")
    write_dataset(tmp_path / "sweep" / "b", RUNS[:3])
    b = open_dataset(str(tmp_path / "sweep" / "b"))
    p = write_predictions(str(tmp_path / "b.h5"), b, np.zeros(3, bool), np.full(3, -1), np.full(3, NAN))
    res = evaluate(str(tmp_path / "sweep"), str(tmp_path / "eval"), figures=False, predictions=[p])
    boards = {m["n_runs"]: [w["detector"] for w in m["leaderboard"]] for m in res["datasets"]}
    assert boards == {6: ["rnstf_bayes"], 3: ["rnstf_bayes", "b"]}
