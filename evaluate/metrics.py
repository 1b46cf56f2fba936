"""Detection, isolation and delay metrics of a drinsgen dataset (no re-simulation).

Definitions (per run; "onset" is the labelled fault time, +∞ for a fault-free run):

* detected: the alarm on at a sample at or after the onset (``verdicts/post_onset_alarm``;
  one raised before the onset and still on is a detection at the onset's first sample);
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
  first threshold) "score > h_ref" is exactly the stored verdict.  Any other detector
  (a :class:`~drinsgen.io.definitions.DetectorRecord`: ``/detectors/<name>`` or a
  predictions file) carries normalised scores, alarm iff score > 1, so ``h_ref`` = 1 (or
  the ``threshold`` its predictions file names, in the units of its own statistic);
* detection-only detectors (``isolates`` false) report their alarms with sensor −1: such
  an alarm is detected but not isolated and blames no system (the confusion matrices get a
  column "alarm, no sensor"), and isolation accuracy and correct diagnosis are None.

The leaderboard's columns and the operating characteristic (ARL to false alarm against
mean detection delay) are in :mod:`.leaderboard`.
"""

from __future__ import annotations

import math

import h5py
import numpy as np
from sklearn.metrics import auc, confusion_matrix, roc_auc_score, roc_curve

from drinsgen.io.definitions import BIAS_UNIT_KINDS, SENSOR_NAMES, DetectorRecord, Verdicts, correct_diagnosis

from .leaderboard import (DEFAULT_FALSE_ALARMS_PER_HOUR, detection_at_false_alarm_rate,
                          operating_characteristic)
from .paper import design_differences

LABELS = list(SENSOR_NAMES) + ["none"]
#: the extra column of the confusion matrices: an alarm that names no sensor
NO_SENSOR = "alarm, no sensor"
SYSTEM_LABELS = ["none", "system 1", "system 2"]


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


def primary_name(ds) -> str:
    """Name of the dataset's primary detector (``/verdicts``, ``/scores``):
    ``<filter_variant>_bayes``, the name the pipeline gives it under ``/detectors``."""
    return f"{ds.attrs.get('filter_variant', 'rnstf')}_bayes"


def primary_record(ds) -> DetectorRecord:
    """The primary detector as a :class:`DetectorRecord`, from ``/verdicts`` and ``/scores``.

    Returns
    -------
    DetectorRecord
        (B,) verdicts; ``score_pre`` / ``score_post`` (B,) normalised,
        ``max_i score_i / h_i`` over the 12 sensors (alarm iff > 1); no operating curve
        (``/scores`` holds the maxima only, not the first passages).
    """
    ver, sc = ds.verdicts, ds.scores
    thresholds = ds.thresholds
    v = Verdicts(ver["alarm"], ver["sensor"], ver["time_s"], ver["post_onset_alarm"],
                 ver["post_onset_sensor"], ver["post_onset_time_s"], ver["n_alarms"],
                 ver["n_alarms_pre_onset"], (sc["pre"] / thresholds).max(1),
                 (sc["post"] / thresholds).max(1))
    return DetectorRecord(primary_name(ds), v, None, True,
                          "the dataset's modified-Bayes test (/verdicts, /scores)")


def run_table(ds, record: DetectorRecord | None = None, h_ref: float | None = None) -> dict[str, np.ndarray]:
    """Per-run arrays used by every metric, for one detector.

    Parameters
    ----------
    ds : Dataset
        The dataset (labels, duration).
    record : DetectorRecord, optional
        The detector to score; default the primary (:func:`primary_record`), whose scores
        are scaled by the dataset's first threshold so that every number is as before.
    h_ref : float, optional
        Scale of the scores (score = ``h_ref`` × normalised score, alarm iff > ``h_ref``):
        default the first threshold for the primary, 1 for a record.

    Returns
    -------
    dict of (B,) arrays (and a few scalars: ``h_ref``, ``name``, ``isolates``, ``curve``,
    ``has_score``, ``budget_grid``, ``duration_s``).
    """
    lab = ds.labels
    primary = record is None
    if primary:
        record = primary_record(ds)
        h_ref = float(ds.thresholds[0]) if h_ref is None else h_ref
    h_ref = 1.0 if h_ref is None else float(h_ref)
    ver = record.verdicts
    onset = lab["fault_time_s"]
    sensor = lab["fault_sensor"].astype(int)
    duration_s = float(ds.attrs["duration_s"])
    fault = sensor >= 0
    pre_hours = np.where(fault, onset, duration_s) / 3600.0
    score_pre = np.asarray(ver.score_pre, dtype=np.float64)
    score_post = np.asarray(ver.score_post, dtype=np.float64)
    # the primary's budget grid is kept as it always was (thresholds 1 … 1e5 on d)
    grid = np.geomspace(1, 1e5, 60) if primary else np.geomspace(h_ref / 100, h_ref * 1000, 60)
    return {
        "sensor": sensor, "fault": fault, "onset": onset, "magnitude": lab["fault_magnitude"],
        "klass": lab.get("fault_class", np.zeros_like(sensor)).astype(int),
        "pre_hours": pre_hours,
        "alarm": np.asarray(ver.alarm).astype(bool), "first_sensor": np.asarray(ver.sensor).astype(int),
        "first_time": np.asarray(ver.time_s, dtype=np.float64),
        "detected": np.asarray(ver.post_onset_alarm).astype(bool) & fault,
        "post_sensor": np.asarray(ver.post_onset_sensor).astype(int),
        "post_time": np.asarray(ver.post_onset_time_s, dtype=np.float64),
        "n_false": np.asarray(ver.n_alarms_pre_onset).astype(int),
        "score_pre": h_ref * score_pre,
        "score_post": h_ref * score_post,
        "h_ref": np.array(h_ref),
        "name": record.name, "isolates": bool(record.isolates), "curve": record.curve,
        "description": record.description,
        # a detector without a statistic (a predictions file with no score) has NaN scores
        "has_score": bool(np.isfinite(score_pre).any() or np.isfinite(score_post).any()),
        "budget_grid": grid, "duration_s": duration_s,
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
    if pos_mask.sum() == 0 or neg_mask.sum() == 0 or not r.get("has_score", True):
        out.update(auc=None, partial_auc_fpr_0_1=None, partial_auc_fpr_0_01=None, fpr=[], tpr=[],
                   thresholds=[], note="ROC needs both fault runs and fault-free time"
                   if r.get("has_score", True) else "no statistic: the detector gave verdicts only")
        return out
    if np.isnan(s).any():
        # a run with no sample of the statistic on its side of the onset: below every score
        s = np.where(np.isnan(s), np.nanmin(s) - 1.0 if np.isfinite(s).any() else 0.0, s)
    fpr, tpr, thr = roc_curve(y, s)
    out.update(auc=float(auc(fpr, tpr)), fpr=fpr.tolist(), tpr=tpr.tolist(),
               thresholds=[float(t) if np.isfinite(t) else None for t in thr])
    for key, max_fpr in (("partial_auc_fpr_0_1", 0.1), ("partial_auc_fpr_0_01", 0.01)):
        try:  # McClish-standardised, as sklearn gives it: 0.5 at chance, 1 perfect
            out[key] = float(roc_auc_score(y, s, max_fpr=max_fpr))
        except ValueError:
            out[key] = None
    return out


def compute_metrics(ds, record: DetectorRecord | None = None, h_ref: float | None = None,
                    target_false_alarms_per_hour: float = DEFAULT_FALSE_ALARMS_PER_HOUR) -> dict:
    """Every metric of one detector on a dataset (the keys of ``metrics.json``).

    Parameters
    ----------
    ds : Dataset
        The dataset.
    record : DetectorRecord, optional
        The detector; default the primary (``/verdicts``, ``/scores``).
    h_ref : float, optional
        Scale of its scores (see :func:`run_table`).
    target_false_alarms_per_hour : float
        The false-alarm rate (1 / ARL_FA, per hour; :mod:`.leaderboard`) at which the
        detection rate of the operating curve is read.

    Returns
    -------
    dict, JSON-serialisable.  Rates are None where undefined (no runs to divide by, and
    isolation for a detection-only detector).
    """
    r = run_table(ds, record, h_ref)
    isolates = r["isolates"]
    fault, n = r["fault"], len(r["fault"])
    n_fault = int(fault.sum())
    detected = r["detected"]
    correct = correct_mask(r)
    delays = (r["post_time"] - r["onset"])[detected]
    hours_ff = float(r["pre_hours"].sum())
    isolated = detected & (r["post_sensor"] == r["sensor"])

    def iso(value):  # isolation figures do not apply to a detector that names no sensor
        return value if isolates else None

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
        "correct_diagnosis_rate": iso(_rate(int(correct.sum()), n_fault)),
        "n_correct": iso(int(correct.sum())),
        "isolation_accuracy": iso(_rate(int(isolated.sum()), int(detected.sum()))),
        "n_undetected": int(n_fault - detected.sum()),
        "delay_s": _stats(delays),
        "ci95": {"detection_rate": wilson_interval(int(detected.sum()), n_fault),
                 "correct_diagnosis_rate": iso(wilson_interval(int(correct.sum()), n_fault)),
                 "isolation_accuracy": iso(wilson_interval(int(isolated.sum()), int(detected.sum()))),
                 "false_alarm_run_rate": wilson_interval(int((r["n_false"] > 0).sum()), n)},
        "detector": r["name"], "isolates": isolates, "description": r["description"],
        "h_ref": float(r["h_ref"]),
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
                            "correct": iso(int((sel & correct).sum())),
                            "delay_s_mean": float(d_i.mean()) if len(d_i) else None}
        if not isolates:
            continue  # Table 2 is over correct diagnoses: nothing to show without isolation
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
    m["confusion"], m["system_confusion"] = confusions(r)
    m["false_alarm_budget"] = false_alarm_budget(r, hours_ff) if r["has_score"] else None
    m["operating_characteristic"] = operating_characteristic(r)
    m["detection_at_false_alarm_rate"] = detection_at_false_alarm_rate(r, target_false_alarms_per_hour)
    kinds = fault_kinds(ds)
    m["per_fault_kind"] = per_fault_kind(r, kinds)
    bias_unit = np.isin(kinds, BIAS_UNIT_KINDS)
    m["per_magnitude_bin"] = per_magnitude_bin(r, bias_unit)
    m["detectability"] = detectability(r, bias_unit, kinds)
    return m


def confusions(r: dict) -> tuple[dict, dict]:
    """The sensor and system confusion matrices of the first alarm (rows: truth).

    An alarm that names no sensor (sensor −1) goes to a last column "alarm, no sensor"
    (never to system 1); that column is there when the detector does not isolate or any of
    its alarms names no sensor, so an isolating detector's matrices are as they always were.

    Returns
    -------
    (sensor confusion, system confusion): dicts with ``labels`` (the rows), ``column_labels``
    and ``matrix`` (rows × columns, counts of runs).
    """
    fault = r["fault"]
    unisolated = r["alarm"] & (r["first_sensor"] < 0)
    extra = bool(unisolated.any()) or not r["isolates"]
    true = np.where(fault, r["sensor"], -1)
    pred = np.where(r["alarm"], np.where(unisolated, -2, r["first_sensor"]), -1)
    order = list(range(12)) + [-1]
    cols = order + ([-2] if extra else [])
    conf = {"labels": LABELS, "column_labels": LABELS + ([NO_SENSOR] if extra else []),
            "rows": "true sensor", "columns": "first confirmed alarm",
            "matrix": confusion_matrix(true, pred, labels=order + [-2])[:len(order), :len(cols)].tolist()}
    sys_true = np.where(fault, 1 + (r["sensor"] % 6) // 3, 0)
    sys_pred = np.where(r["alarm"], np.where(unisolated, 3, 1 + (np.maximum(r["first_sensor"], 0) % 6) // 3), 0)
    scols = [0, 1, 2] + ([3] if extra else [])
    system = {"labels": SYSTEM_LABELS, "column_labels": SYSTEM_LABELS + ([NO_SENSOR] if extra else []),
              "matrix": confusion_matrix(sys_true, sys_pred, labels=[0, 1, 2, 3])[:3, :len(scols)].tolist()}
    return conf, system


def fault_kinds(ds) -> np.ndarray:
    """(B,) str: each run's fault kind, from ``/labels/fault_kind`` (B,) when a dataset has it
    (strings, or integer codes kept as their text), else the ``kind`` attribute of
    ``/labels/fault_magnitude`` of each shard (one kind per shard); ``"none"`` for
    fault-free runs."""
    lab = ds.labels
    if "fault_kind" in lab:
        kinds = np.array([k.decode() if isinstance(k, bytes) else str(k) for k in lab["fault_kind"]], dtype=object)
    else:
        parts = []
        for s in ds.shards:
            with h5py.File(s["path"], "r") as f:
                kind = f["labels/fault_magnitude"].attrs.get("kind", "step")
            parts.append(np.full(s["n"], kind.decode() if isinstance(kind, bytes) else str(kind), dtype=object))
        kinds = np.concatenate(parts) if parts else np.array([], dtype=object)
    return np.where(lab["fault_sensor"] >= 0, kinds, "none").astype(object)


def _group_rates(r: dict, sel: np.ndarray) -> dict:
    """Detection, correct diagnosis and delay over the fault runs ``sel``."""
    detected, correct = r["detected"] & sel, correct_mask(r) & sel
    n = int(sel.sum())
    d = (r["post_time"] - r["onset"])[detected]
    return {"runs": n, "detected": int(detected.sum()),
            "detection_rate": _rate(int(detected.sum()), n),
            "detection_rate_ci95": wilson_interval(int(detected.sum()), n),
            "correct_diagnosis_rate": _rate(int(correct.sum()), n) if r["isolates"] else None,
            "correct_diagnosis_rate_ci95": wilson_interval(int(correct.sum()), n) if r["isolates"] else None,
            "delay_s": _stats(d)}


def per_fault_kind(r: dict, kinds: np.ndarray) -> dict:
    """:func:`_group_rates` and the ROC AUC per fault kind (step, ramp, …) of the fault runs."""
    out = {}
    for kind in sorted(set(kinds[r["fault"]].tolist())):
        sel = r["fault"] & (kinds == kind)
        out[kind] = _group_rates(r, sel) | {"auc": roc(r, sel)["auc"]}
    return out


#: at most this many magnitude bins per sensor type
MAGNITUDE_BINS = 6


def per_magnitude_bin(r: dict, comparable=None) -> dict:
    """:func:`_group_rates` per log-spaced bin of |magnitude|, per sensor type, over the runs
    ``comparable`` (default all) whose magnitudes share a unit: the bias kinds
    (:data:`~drinsgen.model.faults.BIAS_UNIT_KINDS`), not ``sf_step`` (ppm) or ``noise`` (a
    factor).

    The edges are ``geomspace(min, max, n + 1)`` of the type's |magnitude| (deg/h for gyros,
    µg for accelerometers), n = min(#distinct magnitudes, :data:`MAGNITUDE_BINS`), the last
    bin closed; e.g. the paper's 0.1/0.2/0.3 °/h fall in three bins.

    Returns
    -------
    dict: ``gyro`` / ``acc`` → list of ``{"lo", "hi", "unit", …rates}``, ascending.
    """
    out = {}
    comparable = np.ones(len(r["sensor"]), bool) if comparable is None else comparable
    for kind, sel, unit in (("gyro", r["sensor"] < 6, "deg/h"), ("acc", r["sensor"] >= 6, "ug")):
        sel = sel & r["fault"] & comparable
        mags = np.abs(r["magnitude"][sel])
        mags = mags[np.isfinite(mags) & (mags > 0)]
        if not len(mags):
            continue
        lo, hi = float(mags.min()), float(mags.max())
        n_bins = min(len(np.unique(mags)), MAGNITUDE_BINS)
        edges = np.geomspace(lo, hi, n_bins + 1) if hi > lo else np.array([lo, hi])
        which = np.clip(np.searchsorted(edges, np.abs(r["magnitude"]), side="right") - 1, 0, len(edges) - 2)
        rows = []
        for k in range(len(edges) - 1):
            in_bin = sel & (which == k) & np.isfinite(r["magnitude"])
            if in_bin.any():
                rows.append({"lo": float(edges[k]), "hi": float(edges[k + 1]), "unit": unit}
                            | _group_rates(r, in_bin))
        out[kind] = rows
    return out


#: fewest fault runs of a group for a detectability fit
DETECTABILITY_MIN_RUNS = 20


def detectability(r: dict, comparable: np.ndarray, kinds: np.ndarray) -> dict:
    """The detectability curve: P(correct diagnosis | |magnitude|) (P(detected) for a
    detector that does not isolate), a logistic regression on log₁₀|magnitude| per sensor
    type over the bias-unit fault runs ``comparable``, and per kind where it has
    :data:`DETECTABILITY_MIN_RUNS` runs.  The magnitude at 50 % is 10^(−b/a) of the fit
    p = σ(a·log₁₀|m| + b) (scikit-learn, unpenalised), reported when it lies inside the
    sampled range and the curve rises (a > 0); else ``None`` with the reason.

    Returns
    -------
    dict: ``gyro`` / ``acc`` → list of ``{"kind", "runs", "unit", "range", "success",
    "magnitude_50", "slope_per_decade", "note"}`` (``kind`` ``"all"`` first).
    """
    from sklearn.linear_model import LogisticRegression
    success = correct_mask(r) if r["isolates"] else r["detected"]
    out = {}
    for stype, sel, unit in (("gyro", r["sensor"] < 6, "deg/h"), ("acc", r["sensor"] >= 6, "ug")):
        base = sel & r["fault"] & comparable & np.isfinite(r["magnitude"]) & (r["magnitude"] != 0)
        rows = []
        for kind in ["all"] + sorted(set(kinds[base].tolist())):
            g = base if kind == "all" else base & (kinds == kind)
            n = int(g.sum())
            if n < DETECTABILITY_MIN_RUNS:
                continue
            x = np.log10(np.abs(r["magnitude"][g]))[:, None]
            y = success[g].astype(int)
            row = {"kind": kind, "runs": n, "unit": unit, "range": [float(10 ** x.min()), float(10 ** x.max())],
                   "success": int(y.sum()), "magnitude_50": None, "slope_per_decade": None, "note": None}
            if y.min() == y.max():
                row["note"] = "all succeed" if y[0] else "none succeeds"
            else:
                fit = LogisticRegression(C=np.inf).fit(x, y)
                a, b = float(fit.coef_[0, 0]), float(fit.intercept_[0])
                row["slope_per_decade"] = a
                m50 = 10 ** (-b / a) if a > 0 else None
                if m50 is None:
                    row["note"] = "no rise with magnitude"
                elif not row["range"][0] <= m50 <= row["range"][1]:
                    row["note"] = "50 % point outside the sampled range"
                else:
                    row["magnitude_50"] = float(m50)
            rows.append(row)
        if rows:
            out[stype] = rows
    return out


def false_alarm_budget(r: dict, hours_ff: float) -> dict:
    """False-alarm rate and detection rate versus the threshold on d.

    At each threshold h, k(h) = runs whose pre-onset score exceeds h (a run alarms at most
    once in this count); the rate is k/T over the T fault-free hours, with its one-sided
    95 % Poisson upper bound (see :func:`poisson_upper_bound`): with k = 0 the data say only
    "below 3.0/T", never zero."""
    fault = r["fault"]
    n_fault = int(fault.sum())
    grid = np.unique(np.concatenate([r["budget_grid"], [float(r["h_ref"])]]))
    k = [int((r["score_pre"] > h).sum()) for h in grid]
    return {
        "threshold": grid.tolist(),
        "hours_fault_free": hours_ff,
        "runs_with_alarm": k,
        "runs_with_alarm_per_hour": [float(n / hours_ff) if hours_ff else None for n in k],
        "runs_with_alarm_per_hour_ub95": [poisson_upper_bound(n, hours_ff) for n in k],
        "detection_rate": [_rate(int((r["score_post"][fault] > h).sum()), n_fault) for h in grid]}


def class_delay_sums(rows, sums: dict | None = None) -> dict:
    """Per magnitude class, [Σ delay · correct, Σ correct] over Table 2 rows (one per
    magnitude: a class holds several when the sign is random), added into ``sums``."""
    sums = {} if sums is None else sums
    for row in rows:
        if row["delay_s_mean"] is None:
            continue
        acc = sums.setdefault(row["class"], [0.0, 0])
        acc[0] += row["delay_s_mean"] * row["correct"]
        acc[1] += row["correct"]
    return sums


def class_delay_means(sums: dict) -> dict:
    """Class → mean delay over its correct runs (None without one), from :func:`class_delay_sums`."""
    return {c: (s / n if n else None) for c, (s, n) in sorted(sums.items())}


def class_means(m: dict) -> dict:
    """Mean diagnosis time per sensor type and magnitude class, over correct runs."""
    out = {"gyro": {}, "acc": {}}
    for name, rows in m["table2"].items():
        class_delay_sums(rows.values(), out["gyro" if name.startswith("gyro") else "acc"])
    return {k: class_delay_means(v) for k, v in out.items()}
