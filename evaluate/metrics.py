"""Detection, isolation and delay metrics of one detector on a drinsgen dataset.

The protocols are :mod:`.protocol`'s (the first-alarm and restart protocols of quickest
change detection, the time-matched windows of the ROC and the ranking); per run, "onset"
is the labelled fault time (+∞ for a fault-free run), the exposure the pre-onset time,
H the horizon (``horizon_s``):

* top level, the **first-alarm protocol** (the paper's): *detected*, the run's first alarm
  in [onset, onset + H]; *false alarm*, a first alarm before the onset (such a run is never
  detected); *delay*, the first alarm's time − onset over the detected runs; the
  false-alarm rate, the runs with a false alarm over the time on test before their first
  alarm, with the one-sided 95 % Poisson bound χ²₀.₉₅(2k+2)/(2T); *correct diagnosis*
  (the paper's), a fault run whose first alarm comes after the onset and names the faulty
  sensor, whenever before the run's end it comes (the paper's has no horizon: it can exceed
  the detection rate within H); *isolation accuracy*, the detected runs whose alarm names
  the faulty sensor;
* ``restart``: the restart protocol at the detector's threshold, on its statistic per
  stored interval (alarms raised, the ARL to false alarm over the time not in alarm,
  detection within H, delay at the interval's resolution);
* ``roc`` / ``auc`` and ``detection_at_false_alarm_rate``: the time-matched windows (the
  ROC of the window maxima, and the detection probability within H at the false-alarm rate
  r*, with its conditional mean delay);
* detection-only detectors (``isolates`` false) report their alarms with sensor −1: their
  isolation figures and correct diagnosis are None.

Datasets of data version < 8 (and the primary of a dataset without ``/detectors``) have no
statistic per interval: their restart and window figures are None.  The leaderboard and
the paired comparisons are in :mod:`.leaderboard` and :mod:`.pairwise`.
"""

from __future__ import annotations

from dataclasses import dataclass

import h5py
import numpy as np
from sklearn.metrics import confusion_matrix

from drinsgen.io.definitions import BIAS_UNIT_KINDS, SENSOR_NAMES, DetectorRecord, Verdicts, correct_diagnosis

from .paper import design_differences
from .protocol import (DEFAULT_FALSE_ALARMS_PER_HOUR, DEFAULT_HORIZON_S, Runs, Windows, at_false_alarm_rate,
                       false_share_target, first_alarm, matched_windows, rates_at, restart,
                       window_outcomes, window_roc)
from .stats import poisson_upper_bound, wilson_interval

LABELS = list(SENSOR_NAMES) + ["none"]
#: the extra column of the confusion matrices: an alarm that names no sensor
NO_SENSOR = "alarm, no sensor"
SYSTEM_LABELS = ["none", "system 1", "system 2"]


def _rate(k, n):
    return float(k / n) if n else None


def _stats(x: np.ndarray) -> dict:
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {"mean": None, "median": None, "p90": None, "n": 0}
    return {"mean": float(np.mean(x)), "median": float(np.median(x)),
            "p90": float(np.percentile(x, 90)), "n": int(len(x))}


def primary_name(ds) -> str:
    """Name of the dataset's primary detector (``/verdicts``, ``/scores``):
    ``<filter_variant>_bayes``, the name the pipeline gives it under ``/detectors``."""
    return f"{ds.attrs.get('filter_variant', 'rnstf')}_bayes"


def primary_record(ds) -> DetectorRecord:
    """The primary detector as a :class:`DetectorRecord`: its ``/detectors`` record where the
    dataset has one (data version ≥ 8), else from ``/verdicts`` and ``/scores`` (normalised
    scores ``max_i score_i / h_i``, no curve and no statistic per interval)."""
    name = primary_name(ds)
    if name in ds.detector_names:
        return ds.detector(name)
    ver, sc = ds.verdicts, ds.scores
    thresholds = ds.thresholds
    v = Verdicts(ver["alarm"], ver["sensor"], ver["time_s"], ver["post_onset_alarm"],
                 ver["post_onset_sensor"], ver["post_onset_time_s"], ver["n_alarms"],
                 ver["n_alarms_pre_onset"], (sc["pre"] / thresholds).max(1),
                 (sc["post"] / thresholds).max(1))
    return DetectorRecord(name, v, None, True, "the dataset's modified-Bayes test (/verdicts, /scores)")


def dataset_runs(ds, labels: dict | None = None) -> Runs:
    """The dataset's :class:`~.protocol.Runs` (labels and time axis; ``labels``: ``ds.labels``
    when the caller has read them already)."""
    lab = ds.labels if labels is None else labels
    fault = lab["fault_sensor"].astype(int) >= 0
    onset = np.where(fault, np.nan_to_num(lab["fault_time_s"].astype(np.float64), nan=np.inf), np.inf)
    return Runs(onset, fault, np.asarray(ds.time_s, np.float64), float(ds.attrs["duration_s"]),
                lab["trajectory_index"].astype(np.int64))


@dataclass(frozen=True, eq=False)
class RunTable:
    """One detector's runs under the first-alarm protocol (:func:`~.protocol.first_alarm`),
    with their labels: what every figure of :func:`score` is counted from.

    The label fields keep the names of ``/labels``, the first alarm's those of
    :class:`~drinsgen.io.definitions.Verdicts` and the protocol's those of
    :func:`~.protocol.first_alarm`; B runs.

    Attributes
    ----------
    fault_sensor : (B,) int64
        The labelled faulty sensor (index into ``SENSOR_NAMES``), −1 for a fault-free run.
    fault_time_s : (B,) float64
        The labelled onset τ (s since the start of navigation), as stored (NaN for a
        fault-free run; ``runs.onset_s`` holds +∞ there).
    fault_magnitude : (B,) float
        The labelled magnitude in its kind's unit (°/h for a gyro's bias, µg for an
        accelerometer's, ppm for ``sf_step``, a factor for ``noise``).
    fault_class : (B,) int64
        The labelled magnitude class (1–3 in the paper's design; 0 where unlabelled).
    runs : Runs
        The labels and the time axis as the protocols read them (onsets, fault mask,
        exposure, duration).
    alarm : (B,) bool
        The run has a first alarm (``Verdicts.alarm``).
    sensor : (B,) int64
        The sensor the first alarm names, −1 for none (``Verdicts.sensor``).
    time_s : (B,) float64
        The first alarm's time (s; ``Verdicts.time_s``, NaN without an alarm).
    false_alarm : (B,) bool
        The first alarm precedes the onset (every alarm of a fault-free run).
    detected : (B,) bool
        The first alarm lies in [τ, τ + H] (fault runs only).
    late : (B,) bool
        The first alarm comes after τ + H.
    delay_s : (B,) float64
        ``time_s`` − τ where detected (s), NaN elsewhere.
    time_on_test_s : (B,) float64
        min(first alarm, exposure) (s): the run's time on test for the false-alarm rate.
    record : DetectorRecord
        The detector scored (its name, verdicts, operating curve, statistic).
    h_ref : float
        The detector's threshold in its own statistic's units (reported only: every score
        here is normalised, alarm iff > 1).
    horizon_s : float
        H (s), the detection horizon.
    """

    fault_sensor: np.ndarray
    fault_time_s: np.ndarray
    fault_magnitude: np.ndarray
    fault_class: np.ndarray
    runs: Runs
    alarm: np.ndarray
    sensor: np.ndarray
    time_s: np.ndarray
    false_alarm: np.ndarray
    detected: np.ndarray
    late: np.ndarray
    delay_s: np.ndarray
    time_on_test_s: np.ndarray
    record: DetectorRecord
    h_ref: float
    horizon_s: float

    @classmethod
    def of(cls, record: DetectorRecord, runs: Runs, labels: dict, h_ref: float | None = None,
           horizon_s: float = DEFAULT_HORIZON_S) -> RunTable:
        """The table of ``record`` on ``runs`` under the first-alarm protocol.

        Parameters
        ----------
        record : DetectorRecord
            The detector (its (B,) verdicts).
        runs : Runs
            The runs' onsets, fault mask and time axis (:func:`dataset_runs`).
        labels : dict of (B,) arrays
            ``fault_sensor``, ``fault_time_s`` (s), ``fault_magnitude`` and optionally
            ``fault_class`` (0 where absent), as in ``/labels``.
        h_ref : float, optional
            The detector's threshold in its own units (reported only); default 1.
        horizon_s : float
            H (s).
        """
        n = len(runs.fault)
        return cls(fault_sensor=np.asarray(labels["fault_sensor"]).astype(int),
                   fault_time_s=np.asarray(labels["fault_time_s"]).astype(np.float64),
                   fault_magnitude=np.asarray(labels["fault_magnitude"]),
                   fault_class=np.asarray(labels.get("fault_class", np.zeros(n))).astype(int), runs=runs,
                   **first_alarm(record.verdicts, runs, horizon_s), record=record,
                   h_ref=1.0 if h_ref is None else float(h_ref), horizon_s=float(horizon_s))

    @property
    def fault(self) -> np.ndarray:
        """(B,) bool: the run has a fault (``runs.fault``)."""
        return self.runs.fault

    @property
    def exposure_s(self) -> np.ndarray:
        """(B,) float64: the pre-onset time (s; ``runs.exposure_s``)."""
        return self.runs.exposure_s

    @property
    def isolates(self) -> bool:
        """The detector names a sensor with its alarms (``record.isolates``)."""
        return bool(self.record.isolates)


def run_table(ds, record: DetectorRecord | None = None, h_ref: float | None = None,
              horizon_s: float = DEFAULT_HORIZON_S) -> RunTable:
    """One detector's :class:`RunTable` on a dataset.

    Parameters
    ----------
    ds : Dataset
        The dataset (labels, time axis, duration).
    record : DetectorRecord, optional
        The detector; default the primary (:func:`primary_record`).
    h_ref : float, optional
        The detector's threshold in the units of its own statistic (reported only);
        default 1.
    horizon_s : float
        H (s).

    Returns
    -------
    RunTable
    """
    record = primary_record(ds) if record is None else record
    lab = ds.labels
    return RunTable.of(record, dataset_runs(ds, lab), lab, h_ref, horizon_s)


def correct_mask(r: RunTable) -> np.ndarray:
    """(B,) the paper's correct diagnosis: first alarm after the onset, on the faulty sensor."""
    return correct_diagnosis(r.alarm, r.false_alarm.astype(int), r.sensor, r.fault_sensor)


def restart_metrics(S: np.ndarray, r: RunTable) -> dict:
    """The restart protocol's figures over the dataset (:func:`~.protocol.restart`)."""
    rs = restart(S, r.runs, r.horizon_s)
    fault = r.fault
    n_fault = int(fault.sum())
    k = int(rs["n_false"].sum())
    quiet_h = float(rs["quiet_s"].sum()) / 3600.0
    det = rs["detected"]
    return {"n_false_alarms": k, "quiet_hours": quiet_h,
            "false_alarms_per_hour": k / quiet_h if quiet_h > 0 else None,
            "false_alarms_per_hour_ub95": poisson_upper_bound(k, quiet_h),
            "arl_false_alarm_h": quiet_h / k if k else None,
            "runs_with_false_alarm": int((rs["n_false"] > 0).sum()),
            "alarm_at_onset": int(rs["alarm_at_onset"].sum()),
            "detection_rate": _rate(int(det.sum()), n_fault),
            "detection_rate_ci95": wilson_interval(int(det.sum()), n_fault),
            "delay_s": _stats(rs["delay_s"][det]),
            "resolution_s": float(np.median(r.runs.interval_s)) if len(r.runs.interval_s) else None}


def window_metrics(S: np.ndarray, r: RunTable, windows: Windows, target_per_hour: float) -> tuple[dict, dict]:
    """The time-matched windows' headline, and what the paired comparisons need.

    Returns
    -------
    (metrics, paired): ``metrics`` JSON-serialisable (``detection_at_false_alarm_rate``,
    ``roc``, ``window_curve``); ``paired`` the window outcomes and the per-positive
    detections at the matched level (numpy).
    """
    o = window_outcomes(S, r.runs, windows)
    share = false_share_target(target_per_hour, windows.horizon_s)
    tpr, fpr, delay = rates_at(o)
    g, t, f, d = (x[0] for x in at_false_alarm_rate(tpr, fpr, delay, share))
    P = len(windows.positives)
    hits = o["detected"][:, g]
    lv = o["levels"]
    fa = {"target_per_hour": float(target_per_hour), "target_share": share, "horizon_s": windows.horizon_s,
          "level": float(lv[g]), "detection_rate": float(t), "detection_rate_ci95": wilson_interval(int(hits.sum()), P),
          "false_share": float(f), "delay_s_mean": None if not np.isfinite(d) else float(d),
          "n_positive": P, "negatives_per_positive": float(windows.n_negatives.mean()) if P else None}
    one = int(np.searchsorted(lv, 1.0))
    curve = {"levels": lv.tolist(), "tpr": tpr[0].tolist(), "fpr": fpr[0].tolist(),
             "mean_delay_s": [None if not np.isfinite(x) else float(x) for x in delay[0]],
             "own_threshold": {"tpr": float(tpr[0, one]), "fpr": float(fpr[0, one])}}
    sensor = r.fault_sensor[windows.positives]
    roc = {"overall": window_roc(o, windows), "gyro": window_roc(o, windows, sensor < 6),
           "acc": window_roc(o, windows, sensor >= 6)}
    klass = r.fault_class[windows.positives]
    for k in sorted(set(klass.tolist()) - {0}):
        roc[f"class_{k}"] = window_roc(o, windows, klass == k)
    paired = {"windows": o, "detected_at_fa": hits,
              "point": {"detection": float(t), "delay_s": fa["delay_s_mean"], "auc": roc["overall"]["auc"]}}
    return {"detection_at_false_alarm_rate": fa, "roc": roc, "window_curve": curve}, paired


def _no_windows(note: str) -> dict:
    empty = {"auc": None, "partial_auc_fpr_0_1": None, "partial_auc_fpr_0_01": None, "fpr": [], "tpr": [],
             "thresholds": [], "n_positive": 0, "n_negative": 0, "note": note}
    return {"detection_at_false_alarm_rate": {"detection_rate": None, "detection_rate_ci95": None,
                                              "level": None, "note": note},
            "roc": {"overall": empty, "gyro": empty, "acc": empty}, "window_curve": None}


def score(ds, record: DetectorRecord | None = None, h_ref: float | None = None,
          target_false_alarms_per_hour: float = DEFAULT_FALSE_ALARMS_PER_HOUR,
          horizon_s: float = DEFAULT_HORIZON_S, windows: Windows | None = None) -> tuple[dict, dict]:
    """Every metric of one detector on a dataset, and its per-run outcomes for the paired
    comparisons.

    Parameters
    ----------
    ds : Dataset
        The dataset.
    record : DetectorRecord, optional
        The detector; default the primary.
    h_ref : float, optional
        Its threshold in its own units (reported).
    target_false_alarms_per_hour : float
        r*, the false-alarm rate at which the detection probability is read.
    horizon_s : float
        H (s).
    windows : Windows, optional
        The dataset's time-matched windows (made here when not given; pass them to score
        several detectors on the same windows).

    Returns
    -------
    (metrics, paired): ``metrics`` the keys of ``metrics.json`` (None where undefined);
    ``paired`` the (F,) correct diagnoses, the window outcomes and the (P,) detections at
    the matched level (:func:`~.pairwise.compare`).
    """
    r = run_table(ds, record, h_ref, horizon_s)
    isolates = r.isolates
    fault, n = r.fault, len(r.fault)
    n_fault = int(fault.sum())
    detected = r.detected
    correct = correct_mask(r)
    delays = r.delay_s[detected]
    hours = float((r.exposure_s / 3600.0).sum())
    on_test = float((r.time_on_test_s / 3600.0).sum())
    n_fa = int(r.false_alarm.sum())
    isolated = detected & (r.sensor == r.fault_sensor)

    def iso(value):  # isolation figures do not apply to a detector that names no sensor
        return value if isolates else None

    m = {
        "dataset": ds.name, "paths": ds.paths, "config_hash": str(ds.attrs["config_hash"]),
        "paper_design_differences": design_differences(ds.config),
        "detector": r.record.name, "isolates": isolates, "description": r.record.description,
        "h_ref": float(r.h_ref), "horizon_s": float(horizon_s),
        "n_runs": n, "n_fault_runs": n_fault, "n_fault_free_runs": int(n - n_fault),
        "hours_fault_free": hours, "hours_on_test": on_test,
        "protocol": "first alarm",
        "detection_rate": _rate(int(detected.sum()), n_fault),
        "missed_detection_rate": _rate(int(n_fault - detected.sum()), n_fault),
        "n_undetected": int(n_fault - detected.sum()),
        "n_late": int(r.late.sum()),
        "n_false_alarms": n_fa, "runs_with_false_alarm": n_fa,
        "n_fault_runs_with_false_alarm": int((r.false_alarm & fault).sum()),
        "false_alarms_per_hour": n_fa / on_test if on_test > 0 else None,
        "false_alarms_per_hour_ub95": poisson_upper_bound(n_fa, on_test),
        "correct_diagnosis_rate": iso(_rate(int(correct.sum()), n_fault)),
        "n_correct": iso(int(correct.sum())),
        "isolation_accuracy": iso(_rate(int(isolated.sum()), int(detected.sum()))),
        "delay_s": _stats(delays),
        "ci95": {"detection_rate": wilson_interval(int(detected.sum()), n_fault),
                 "correct_diagnosis_rate": iso(wilson_interval(int(correct.sum()), n_fault)),
                 "isolation_accuracy": iso(wilson_interval(int(isolated.sum()), int(detected.sum()))),
                 "false_alarm_run_rate": wilson_interval(n_fa, n)},
    }
    S = r.record.statistic_max
    paired = {"isolates": isolates, "correct": correct[fault] if isolates else None,
              "windows": None, "detected_at_fa": None,
              "point": {"detection": None, "delay_s": None, "auc": None}}
    if S is None:
        note = "no statistic per stored interval (data version < 8, or /verdicts only)"
        m["restart"] = None
        m.update(_no_windows(note))
    else:
        m["restart"] = restart_metrics(S, r)
        windows = matched_windows(r.runs, horizon_s) if windows is None else windows
        if len(windows.positives):
            wm, pw = window_metrics(S, r, windows, target_false_alarms_per_hour)
            m.update(wm)
            paired.update(pw)
        else:
            m.update(_no_windows("no fault run has another run fault-free over its window"))
    m["auc"] = m["roc"]["overall"]["auc"]
    per_sensor = {}
    table2 = {}
    for i, name in enumerate(SENSOR_NAMES):
        sel = r.fault_sensor == i
        if not sel.any():
            continue
        d_i = r.delay_s[sel & detected]
        per_sensor[name] = {"runs": int(sel.sum()), "detected": int((sel & detected).sum()),
                            "correct": iso(int((sel & correct).sum())),
                            "delay_s_mean": float(d_i.mean()) if len(d_i) else None}
        if not isolates:
            continue  # Table 2 is over correct diagnoses: nothing to show without isolation
        rows = {}
        for mag in sorted(set(r.fault_magnitude[sel].tolist())):
            s2 = sel & (r.fault_magnitude == mag)
            good = s2 & correct
            dl = (r.time_s - r.fault_time_s)[good]
            rows[f"{mag:g}"] = {"runs": int(s2.sum()), "correct": int(good.sum()),
                                "delay_s_mean": float(dl.mean()) if len(dl) else None,
                                "class": int(np.max(r.fault_class[s2]))}
        table2[name] = rows
    m["per_sensor"] = per_sensor
    m["table2"] = table2
    m["confusion"], m["system_confusion"] = confusions(r)
    m["operating_characteristic"] = operating_characteristic(r)
    kinds = fault_kinds(ds)
    auc_of = None
    if paired["windows"] is not None:
        def auc_of(sel, o=paired["windows"], w=windows):
            return window_roc(o, w, sel[w.positives])["auc"]
    m["per_fault_kind"] = per_fault_kind(r, kinds, auc_of)
    bias_unit = np.isin(kinds, BIAS_UNIT_KINDS)
    m["per_magnitude_bin"] = per_magnitude_bin(r, bias_unit)
    m["detectability"] = detectability(r, bias_unit, kinds)
    return m, paired


def compute_metrics(ds, record: DetectorRecord | None = None, h_ref: float | None = None,
                    target_false_alarms_per_hour: float = DEFAULT_FALSE_ALARMS_PER_HOUR,
                    horizon_s: float = DEFAULT_HORIZON_S) -> dict:
    """The metrics of one detector (:func:`score` without its paired outcomes)."""
    return score(ds, record, h_ref, target_false_alarms_per_hour, horizon_s)[0]


def operating_characteristic(r: RunTable) -> dict | None:
    """The first-alarm protocol over the levels of the detector's operating curve.

    At each level h of its normalised statistic, from the (B, G) first passages τ_pre(h)
    (before the onset) and τ_post(h) (at or after it): the ARL to false alarm, Σ_runs
    min(τ_pre(h), exposure) / #(runs with τ_pre(h)), the maximum-likelihood mean of an
    exponential time to false alarm with the quiet runs censored (None, i.e. ∞, when no
    run alarms); the detection fraction, the fault runs with no τ_pre(h) and a τ_post(h)
    within H of the onset; the mean delay τ_post(h) − onset over them.

    Returns
    -------
    dict of lists over the G levels, or None without a curve: ``levels``,
    ``arl_false_alarm_h``, ``runs_with_pre_onset_alarm``, ``false_alarms_per_hour``,
    ``mean_delay_s``, ``detection_fraction``, ``exposure_h``, ``horizon_s``.
    """
    curve = r.record.curve
    if curve is None:
        return None
    pre = np.asarray(curve.first_pre_s, dtype=np.float64)
    post = np.asarray(curve.first_post_s, dtype=np.float64)
    # through hours and back, as these figures have always been computed: the exposure
    # itself would move the last bit of some ARLs (x / 3600 · 3600 ≠ x for 9 % of whole seconds)
    exposure_s = (r.exposure_s / 3600.0 * 3600.0)[:, None]
    alarmed = np.isfinite(pre)
    k = alarmed.sum(0)
    on_test_s = np.where(alarmed, np.minimum(pre, exposure_s), exposure_s).sum(0)
    fault = r.fault
    n_fault = int(fault.sum())
    onset = np.where(fault, r.fault_time_s, 0.0)[:, None]
    hit = np.isfinite(post) & fault[:, None] & ~alarmed & (post - onset <= r.horizon_s)
    delay = np.where(hit, post - onset, 0.0)
    n_hit = hit.sum(0)
    return {
        "levels": [float(h) for h in curve.levels],
        "arl_false_alarm_h": [float(t / 3600.0 / n) if n else None for t, n in zip(on_test_s, k)],
        "runs_with_pre_onset_alarm": [int(n) for n in k],
        "false_alarms_per_hour": [float(n * 3600.0 / t) if t > 0 else None for t, n in zip(on_test_s, k)],
        "mean_delay_s": [float(d / n) if n else None for d, n in zip(delay.sum(0), n_hit)],
        "detection_fraction": [float(n / n_fault) if n_fault else None for n in n_hit],
        "exposure_h": float((r.exposure_s / 3600.0).sum()), "horizon_s": r.horizon_s,
    }


def confusions(r: RunTable) -> tuple[dict, dict]:
    """The sensor and system confusion matrices of the first alarm (rows: truth).

    An alarm that names no sensor (sensor −1) goes to a last column "alarm, no sensor"
    (never to system 1); that column is there when the detector does not isolate or any of
    its alarms names no sensor, so an isolating detector's matrices are as they always were.

    Returns
    -------
    (sensor confusion, system confusion): dicts with ``labels`` (the rows), ``column_labels``
    and ``matrix`` (rows × columns, counts of runs).
    """
    fault = r.fault
    unisolated = r.alarm & (r.sensor < 0)
    extra = bool(unisolated.any()) or not r.isolates
    true = np.where(fault, r.fault_sensor, -1)
    pred = np.where(r.alarm, np.where(unisolated, -2, r.sensor), -1)
    order = list(range(12)) + [-1]
    cols = order + ([-2] if extra else [])
    conf = {"labels": LABELS, "column_labels": LABELS + ([NO_SENSOR] if extra else []),
            "rows": "true sensor", "columns": "first confirmed alarm",
            "matrix": confusion_matrix(true, pred, labels=order + [-2])[:len(order), :len(cols)].tolist()}
    sys_true = np.where(fault, 1 + (r.fault_sensor % 6) // 3, 0)
    sys_pred = np.where(r.alarm, np.where(unisolated, 3, 1 + (np.maximum(r.sensor, 0) % 6) // 3), 0)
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


def _group_rates(r: RunTable, sel: np.ndarray) -> dict:
    """Detection, correct diagnosis and delay over the fault runs ``sel``."""
    detected, correct = r.detected & sel, correct_mask(r) & sel
    n = int(sel.sum())
    d = r.delay_s[detected]
    return {"runs": n, "detected": int(detected.sum()),
            "detection_rate": _rate(int(detected.sum()), n),
            "detection_rate_ci95": wilson_interval(int(detected.sum()), n),
            "correct_diagnosis_rate": _rate(int(correct.sum()), n) if r.isolates else None,
            "correct_diagnosis_rate_ci95": wilson_interval(int(correct.sum()), n) if r.isolates else None,
            "delay_s": _stats(d)}


def per_fault_kind(r: RunTable, kinds: np.ndarray, auc_of=None) -> dict:
    """:func:`_group_rates` and the windows' ROC AUC (``auc_of(mask over runs)``, None without
    windows) per fault kind (step, ramp, …) of the fault runs."""
    out = {}
    for kind in sorted(set(kinds[r.fault].tolist())):
        sel = r.fault & (kinds == kind)
        out[kind] = _group_rates(r, sel) | {"auc": auc_of(sel) if auc_of is not None else None}
    return out


#: at most this many magnitude bins per sensor type
MAGNITUDE_BINS = 6


def per_magnitude_bin(r: RunTable, comparable=None) -> dict:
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
    comparable = np.ones(len(r.fault_sensor), bool) if comparable is None else comparable
    for kind, sel, unit in (("gyro", r.fault_sensor < 6, "°/h"), ("acc", r.fault_sensor >= 6, "µg")):
        sel = sel & r.fault & comparable
        mags = np.abs(r.fault_magnitude[sel])
        mags = mags[np.isfinite(mags) & (mags > 0)]
        if not len(mags):
            continue
        lo, hi = float(mags.min()), float(mags.max())
        n_bins = min(len(np.unique(mags)), MAGNITUDE_BINS)
        edges = np.geomspace(lo, hi, n_bins + 1) if hi > lo else np.array([lo, hi])
        which = np.clip(np.searchsorted(edges, np.abs(r.fault_magnitude), side="right") - 1, 0, len(edges) - 2)
        rows = []
        for k in range(len(edges) - 1):
            in_bin = sel & (which == k) & np.isfinite(r.fault_magnitude)
            if in_bin.any():
                rows.append({"lo": float(edges[k]), "hi": float(edges[k + 1]), "unit": unit}
                            | _group_rates(r, in_bin))
        out[kind] = rows
    return out


#: fewest fault runs of a group for a detectability fit
DETECTABILITY_MIN_RUNS = 20


def detectability(r: RunTable, comparable: np.ndarray, kinds: np.ndarray) -> dict:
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
    success = correct_mask(r) if r.isolates else r.detected
    out = {}
    for stype, sel, unit in (("gyro", r.fault_sensor < 6, "°/h"), ("acc", r.fault_sensor >= 6, "µg")):
        base = sel & r.fault & comparable & np.isfinite(r.fault_magnitude) & (r.fault_magnitude != 0)
        rows = []
        for kind in ["all"] + sorted(set(kinds[base].tolist())):
            g = base if kind == "all" else base & (kinds == kind)
            n = int(g.sum())
            if n < DETECTABILITY_MIN_RUNS:
                continue
            x = np.log10(np.abs(r.fault_magnitude[g]))[:, None]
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


__all__ = ["LABELS", "NO_SENSOR", "SYSTEM_LABELS", "primary_name", "primary_record",
           "dataset_runs", "RunTable", "run_table", "correct_mask", "restart_metrics", "window_metrics",
           "score", "compute_metrics", "operating_characteristic", "confusions", "fault_kinds",
           "per_fault_kind", "MAGNITUDE_BINS", "per_magnitude_bin", "DETECTABILITY_MIN_RUNS",
           "detectability", "class_delay_sums", "class_delay_means", "class_means"]
