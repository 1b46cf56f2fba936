"""Detection, isolation and delay metrics of a drinsgen dataset (no re-simulation).

Definitions (per run; "onset" is the labelled fault time, +∞ for a fault-free run):

* detected: a confirmed alarm at or after the onset (``verdicts/post_onset_alarm``);
* false alarm: a confirmed alarm before the onset (``n_alarms_pre_onset > 0``);
* correct diagnosis (the paper's sense): the first confirmed alarm is after the onset and
  isolates the faulty sensor, i.e. detected, right sensor, no earlier false alarm;
* delay: declared time of the first confirmed alarm at or after the onset − onset, over the
  detected runs (a run with an earlier false alarm counts with its first post-onset alarm;
  missed and fault-free runs have no delay).  Table 2's delays are narrower: the first
  confirmed alarm of the run, over the correct diagnoses only;
* false-alarm rate: with k alarms in T fault-free hours, the point estimate k/T and the
  one-sided 95 % Poisson upper bound χ²₀.₉₅(2k+2)/(2T) (= −ln 0.05 / T ≈ 3.0/T for k = 0),
  the rate that T hours can rule out;
* ROC: each fault run gives a positive sample with its post-onset score, each run with
  pre-onset time gives a negative sample with its pre-onset score.  A run's score is
  ``h_ref · max_i score_i / h_i``, so that at the dataset's thresholds (``h_ref`` = the
  first threshold) "score > h_ref" is exactly the stored verdict.
"""

from __future__ import annotations

import math

import numpy as np
from sklearn.metrics import auc, confusion_matrix, roc_auc_score, roc_curve

from drinsgen.io.definitions import SENSOR_NAMES, correct_diagnosis

from .paper import design_differences

LABELS = list(SENSOR_NAMES) + ["none"]


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> list[float] | None:
    """95 % Wilson score interval for a binomial proportion (None when n = 0)."""
    if n == 0:
        return None
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return [max(0.0, centre - half), min(1.0, centre + half)]


def poisson_upper_bound(k: int, hours: float, confidence: float = 0.95) -> float | None:
    """One-sided upper confidence bound of a Poisson rate (per hour) with ``k`` events seen
    in ``hours``: ``chi2.ppf(confidence, 2k+2) / (2 hours)``, i.e. the rate λ at which
    P(N ≤ k | λ·hours) = 1 − confidence (None when ``hours`` is 0).

    Solved here without scipy: P(N ≤ k | μ) falls monotonically in μ, so bisection on μ
    (k = 0 is closed-form: −ln(1 − confidence))."""
    if not hours or hours <= 0:
        return None
    k = int(k)
    if k < 0:
        raise ValueError(f"k = {k}: a count of events is never negative")
    alpha = 1.0 - confidence
    if k == 0:
        return -math.log(alpha) / hours
    i = np.arange(k + 1)
    log_fact = np.array([math.lgamma(j + 1.0) for j in i])

    def cdf(mu):
        return float(np.exp(-mu + i * math.log(mu) - log_fact).sum())

    lo, hi = float(k), k + 10.0 * math.sqrt(k + 1.0) + 10.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if cdf(mid) > alpha:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * hi:
            break
    return 0.5 * (lo + hi) / hours


def _rate(k, n):
    return float(k / n) if n else None


def _stats(x: np.ndarray) -> dict:
    if len(x) == 0:
        return {"mean": None, "median": None, "p90": None, "n": 0}
    return {"mean": float(np.mean(x)), "median": float(np.median(x)),
            "p90": float(np.percentile(x, 90)), "n": int(len(x))}


def run_table(ds) -> dict[str, np.ndarray]:
    """Per-run arrays used by every metric."""
    lab, ver, sc = ds.labels, ds.verdicts, ds.scores
    thresholds = ds.thresholds
    h_ref = float(thresholds[0])
    onset = lab["fault_time_s"]
    sensor = lab["fault_sensor"].astype(int)
    duration_s = float(ds.attrs["duration_s"])
    fault = sensor >= 0
    pre_hours = np.where(fault, onset, duration_s) / 3600.0
    return {
        "sensor": sensor, "fault": fault, "onset": onset, "magnitude": lab["fault_magnitude"],
        "klass": lab.get("fault_class", np.zeros_like(sensor)).astype(int),
        "pre_hours": pre_hours,
        "alarm": ver["alarm"].astype(bool), "first_sensor": ver["sensor"].astype(int),
        "first_time": ver["time_s"], "detected": ver["post_onset_alarm"].astype(bool) & fault,
        "post_sensor": ver["post_onset_sensor"].astype(int), "post_time": ver["post_onset_time_s"],
        "n_false": ver["n_alarms_pre_onset"].astype(int),
        "score_pre": h_ref * (sc["pre"] / thresholds).max(1),
        "score_post": h_ref * (sc["post"] / thresholds).max(1),
        "h_ref": np.array(h_ref),
    }


def correct_mask(r) -> np.ndarray:
    return correct_diagnosis(r["alarm"], r["n_false"], r["first_sensor"], r["sensor"])


def roc(r, positives=None) -> dict:
    """ROC from the stored scores; positives restricted by a mask over runs (fault runs)."""
    pos_mask = r["fault"] if positives is None else (r["fault"] & positives)
    neg_mask = r["pre_hours"] > 0
    y = np.concatenate([np.ones(pos_mask.sum()), np.zeros(neg_mask.sum())])
    s = np.concatenate([r["score_post"][pos_mask], r["score_pre"][neg_mask]])
    h = float(r["h_ref"])
    op = {"threshold": h,
          "tpr": _rate(int((r["score_post"][pos_mask] > h).sum()), int(pos_mask.sum())),
          "fpr": _rate(int((r["score_pre"][neg_mask] > h).sum()), int(neg_mask.sum()))}
    out = {"n_positive": int(pos_mask.sum()), "n_negative": int(neg_mask.sum()), "operating_point": op}
    if pos_mask.sum() == 0 or neg_mask.sum() == 0:
        out.update(auc=None, partial_auc_fpr_0_1=None, fpr=[], tpr=[], thresholds=[],
                   note="ROC needs both fault runs and fault-free time")
        return out
    fpr, tpr, thr = roc_curve(y, s)
    out.update(auc=float(auc(fpr, tpr)), fpr=fpr.tolist(), tpr=tpr.tolist(),
               thresholds=[float(t) if np.isfinite(t) else None for t in thr])
    try:
        out["partial_auc_fpr_0_1"] = float(roc_auc_score(y, s, max_fpr=0.1))
    except ValueError:
        out["partial_auc_fpr_0_1"] = None
    return out


def compute_metrics(ds) -> dict:
    r = run_table(ds)
    fault, n = r["fault"], len(r["fault"])
    n_fault = int(fault.sum())
    detected = r["detected"]
    correct = correct_mask(r)
    delays = (r["post_time"] - r["onset"])[detected]
    hours_ff = float(r["pre_hours"].sum())
    isolated = detected & (r["post_sensor"] == r["sensor"])
    m = {
        "dataset": ds.name, "paths": ds.paths, "config_hash": str(ds.attrs["config_hash"]),
        "paper_design_differences": design_differences(ds.config),
        "n_detected_after_false_alarm": int((detected & (r["n_false"] > 0)).sum()),
        "n_runs": n, "n_fault_runs": n_fault, "n_fault_free_runs": int(n - n_fault),
        "hours_fault_free": hours_ff,
        "detection_rate": _rate(int(detected.sum()), n_fault),
        "missed_detection_rate": _rate(int(n_fault - detected.sum()), n_fault),
        "false_alarms_per_hour": (float(r["n_false"].sum()) / hours_ff) if hours_ff > 0 else None,
        "false_alarms_per_hour_ub95": poisson_upper_bound(int(r["n_false"].sum()), hours_ff),
        "n_false_alarms": int(r["n_false"].sum()),
        "runs_with_false_alarm": int((r["n_false"] > 0).sum()),
        "correct_diagnosis_rate": _rate(int(correct.sum()), n_fault),
        "n_correct": int(correct.sum()),
        "isolation_accuracy": _rate(int(isolated.sum()), int(detected.sum())),
        "n_undetected": int(n_fault - detected.sum()),
        "delay_s": _stats(delays),
        "ci95": {"detection_rate": wilson_interval(int(detected.sum()), n_fault),
                 "correct_diagnosis_rate": wilson_interval(int(correct.sum()), n_fault),
                 "isolation_accuracy": wilson_interval(int(isolated.sum()), int(detected.sum())),
                 "false_alarm_run_rate": wilson_interval(int((r["n_false"] > 0).sum()), n)},
    }
    rc = roc(r)
    m["auc"] = rc["auc"]
    m["roc"] = {"overall": rc,
                "gyro": roc(r, r["sensor"] < 6), "acc": roc(r, r["sensor"] >= 6)}
    for k in sorted(set(r["klass"][fault].tolist()) - {0}):
        m["roc"][f"class_{k}"] = roc(r, r["klass"] == k)
    per_sensor = {}
    table2 = {}
    for i, name in enumerate(SENSOR_NAMES):
        sel = r["sensor"] == i
        if not sel.any():
            continue
        d_i = (r["post_time"] - r["onset"])[sel & detected]
        per_sensor[name] = {"runs": int(sel.sum()), "detected": int((sel & detected).sum()),
                            "correct": int((sel & correct).sum()),
                            "delay_s_mean": float(d_i.mean()) if len(d_i) else None}
        rows = {}
        for mag in sorted(set(r["magnitude"][sel].tolist())):
            s2 = sel & (r["magnitude"] == mag)
            good = s2 & correct
            dl = (r["first_time"] - r["onset"])[good]
            rows[f"{mag:g}"] = {"runs": int(s2.sum()), "correct": int(good.sum()),
                                "delay_s_mean": float(dl.mean()) if len(dl) else None,
                                "class": int(np.max(r["klass"][s2]))}
        table2[name] = rows
    m["per_sensor"] = per_sensor
    m["table2"] = table2
    true = np.where(fault, r["sensor"], -1)
    pred = np.where(r["alarm"], r["first_sensor"], -1)
    order = list(range(12)) + [-1]
    m["confusion"] = {"labels": LABELS, "rows": "true sensor", "columns": "first confirmed alarm",
                      "matrix": confusion_matrix(true, pred, labels=order).tolist()}
    sys_true = np.where(fault, 1 + (r["sensor"] % 6) // 3, 0)
    sys_pred = np.where(r["alarm"], 1 + (np.maximum(r["first_sensor"], 0) % 6) // 3, 0)
    m["system_confusion"] = {"labels": ["none", "system 1", "system 2"],
                             "matrix": confusion_matrix(sys_true, sys_pred, labels=[0, 1, 2]).tolist()}
    m["false_alarm_budget"] = false_alarm_budget(r, hours_ff)
    return m


def false_alarm_budget(r: dict, hours_ff: float) -> dict:
    """False-alarm rate and detection rate versus the threshold on d.

    At each threshold h, k(h) = runs whose pre-onset score exceeds h (a run alarms at most
    once in this count); the rate is k/T over the T fault-free hours, with its one-sided
    95 % Poisson upper bound (see :func:`poisson_upper_bound`): with k = 0 the data say only
    "below 3.0/T", never zero."""
    fault = r["fault"]
    n_fault = int(fault.sum())
    grid = np.unique(np.concatenate([np.geomspace(1, 1e5, 60), [float(r["h_ref"])]]))
    k = [int((r["score_pre"] > h).sum()) for h in grid]
    return {
        "threshold": grid.tolist(),
        "hours_fault_free": hours_ff,
        "runs_with_alarm": k,
        "runs_with_alarm_per_hour": [float(n / hours_ff) if hours_ff else None for n in k],
        "runs_with_alarm_per_hour_ub95": [poisson_upper_bound(n, hours_ff) for n in k],
        "detection_rate": [_rate(int((r["score_post"][fault] > h).sum()), n_fault) for h in grid]}


def class_means(m: dict) -> dict:
    """Mean diagnosis time per sensor type and magnitude class, over correct runs."""
    out = {"gyro": {}, "acc": {}}
    for name, rows in m["table2"].items():
        kind = "gyro" if name.startswith("gyro") else "acc"
        for mag, row in rows.items():
            if row["delay_s_mean"] is None:
                continue
            acc = out[kind].setdefault(row["class"], [0.0, 0])
            acc[0] += row["delay_s_mean"] * row["correct"]
            acc[1] += row["correct"]
    return {k: {c: (s / n if n else None) for c, (s, n) in sorted(v.items())} for k, v in out.items()}
