"""Ranking detectors on one dataset, and their operating characteristic.

Definitions (per detector; exposure before the onset = onset for a fault run, the run's
duration for a fault-free one; T = the summed exposure in hours, "fault-free hours"):

* operating characteristic (quickest change detection), from the detector's
  :class:`~drinsgen.io.definitions.OperatingCurve`, at each level h of its normalised
  statistic: the mean time to a false alarm, ARL_FA(h) = Σ_runs min(τ_pre(h), exposure) /
  #(runs with τ_pre(h)), the maximum-likelihood mean of an exponential time to false alarm
  when runs that never alarm before the onset are censored at their exposure (None, i.e.
  ∞, when no run alarms); the mean detection delay, mean over the fault runs with a
  τ_post(h) of τ_post(h) − onset; and the detection fraction, #(fault runs with
  τ_post(h)) / #fault runs.  τ are first exceedances of the statistic: for the built-in
  detectors it already carries their confirmation (Bayes) or declaration lag (χ²), so at
  their own level 1 the delays are the verdicts'; a predictions file's score has whatever
  its author put in it;
* detection rate at a false-alarm rate r* (default 0.01 per hour): at the lowest level h
  whose false-alarm rate 1 / ARL_FA(h) (the same censored estimate: pre-onset alarms over
  the time on test before them) is at most r*, the detection fraction there (None without
  a curve, or when no level of the curve is that quiet);
* ranking (``rank``, isolating detectors only): by correct-diagnosis rate, then ROC AUC,
  then detection rate, descending; ``detection_rank`` (every detector, detection-only ones
  included): by ROC AUC, then detection rate at r*, then detection rate, descending; in
  both, then by the shorter mean delay.  A metric that is None sorts last; detectors equal
  in every key share a rank (1, 1, 3: the next rank counts the detectors above).
"""

from __future__ import annotations

import numpy as np

#: the false-alarm rate (per fault-free hour) at which the leaderboard reads detection rates
DEFAULT_FALSE_ALARMS_PER_HOUR = 0.01


def operating_characteristic(r: dict) -> dict | None:
    """ARL to false alarm, mean delay and detection fraction per level of the curve.

    Parameters
    ----------
    r : dict
        A run table (:func:`~drinsgen.evaluate.metrics.run_table`) whose ``curve`` is an
        :class:`~drinsgen.io.definitions.OperatingCurve` with (B, G) first passages (s).

    Returns
    -------
    dict of lists over the G levels, or None without a curve: ``levels``;
    ``arl_false_alarm_h`` (h; None where no run alarms before its onset: infinite);
    ``runs_with_pre_onset_alarm``; ``false_alarms_per_hour`` (1 / ARL_FA, 0 where no run
    alarms);
    ``mean_delay_s`` (None where no fault run is detected); ``detection_fraction``
    (None without fault runs); ``exposure_h`` (T).
    """
    curve = r.get("curve")
    if curve is None:
        return None
    pre = np.asarray(curve.first_pre_s, dtype=np.float64)
    post = np.asarray(curve.first_post_s, dtype=np.float64)
    exposure_s = (r["pre_hours"] * 3600.0)[:, None]
    hours = float(r["pre_hours"].sum())
    alarmed = np.isfinite(pre)
    k = alarmed.sum(0)
    # censored exponential MLE: total time on test over the number of failures
    on_test_s = np.where(alarmed, np.minimum(pre, exposure_s), exposure_s).sum(0)
    fault = r["fault"]
    n_fault = int(fault.sum())
    hit = np.isfinite(post) & fault[:, None]
    delay = np.where(hit, post - np.where(fault, r["onset"], 0.0)[:, None], 0.0)
    n_hit = hit.sum(0)
    return {
        "levels": [float(h) for h in curve.levels],
        "arl_false_alarm_h": [float(t / 3600.0 / n) if n else None for t, n in zip(on_test_s, k)],
        "runs_with_pre_onset_alarm": [int(n) for n in k],
        "false_alarms_per_hour": [float(n * 3600.0 / t) if t > 0 else None for t, n in zip(on_test_s, k)],
        "mean_delay_s": [float(d / n) if n else None for d, n in zip(delay.sum(0), n_hit)],
        "detection_fraction": [float(n / n_fault) if n_fault else None for n in n_hit],
        "exposure_h": hours,
    }


def detection_at_false_alarm_rate(r: dict, target_per_hour: float = DEFAULT_FALSE_ALARMS_PER_HOUR) -> dict:
    """The detection fraction at the lowest level whose pre-onset alarm rate ≤ the target.

    Parameters
    ----------
    r : dict
        A run table with an operating ``curve`` (else the value is None).
    target_per_hour : float
        The false-alarm rate r* (1 / ARL_FA, per hour).

    Returns
    -------
    dict: ``target_per_hour``, ``level`` (of the normalised statistic; None if none
    qualifies), ``false_alarms_per_hour`` (the rate there), ``detection_rate`` and its
    ``detection_rate_ci95`` (Wilson), ``note`` when None.
    """
    from .metrics import wilson_interval  # metrics imports this module

    out = {"target_per_hour": float(target_per_hour), "level": None, "false_alarms_per_hour": None,
           "detection_rate": None, "detection_rate_ci95": None}
    oc = operating_characteristic(r)
    if oc is None:
        return out | {"note": "no operating curve"}
    if not oc["exposure_h"]:
        return out | {"note": "no pre-onset time"}
    n_fault = int(r["fault"].sum())
    for g, rate in enumerate(oc["false_alarms_per_hour"]):
        if rate is not None and rate <= target_per_hour:
            frac = oc["detection_fraction"][g]
            hits = 0 if frac is None else round(frac * n_fault)
            return out | {"level": oc["levels"][g], "false_alarms_per_hour": rate, "detection_rate": frac,
                          "detection_rate_ci95": wilson_interval(hits, n_fault)}
    return out | {"note": f"no level of the curve has at most {target_per_hour:g} false alarms per hour"}


def _key(*values, delay_s=None):
    """Sort key: ``values`` descending, then ``delay_s`` ascending; None last in each."""
    return tuple((v is None, -(v or 0.0)) for v in values) + ((delay_s is None, delay_s or 0.0),)


def _ranked(rows: list[dict], key, field: str) -> list[dict]:
    """``rows`` sorted by ``key``, each given its rank in ``field``: 1 + the number of rows
    with a strictly better key, so that rows with equal keys share a rank."""
    rows = sorted(rows, key=key)
    for i, w in enumerate(rows):
        w[field] = rows[i - 1][field] if i and key(w) == key(rows[i - 1]) else i + 1
    return rows


def leaderboard(detectors: dict[str, dict]) -> list[dict]:
    """One row per detector, ordered: isolating detectors by ``rank``, then detection-only
    ones by ``detection_rank`` (see the module docstring for both rules).

    Parameters
    ----------
    detectors : dict
        Detector name → its metrics (:func:`~drinsgen.evaluate.metrics.compute_metrics`).

    Returns
    -------
    list of dict: the leaderboard columns of each detector.
    """
    rows = []
    for name, m in detectors.items():
        roc = m["roc"]["overall"]
        fa = m["detection_at_false_alarm_rate"]
        rows.append({
            "detector": name, "isolates": m["isolates"], "description": m.get("description", ""),
            "auc": m["auc"], "partial_auc_fpr_0_01": roc.get("partial_auc_fpr_0_01"),
            "partial_auc_fpr_0_1": roc.get("partial_auc_fpr_0_1"),
            "detection_rate_at_fa": fa["detection_rate"], "detection_rate_at_fa_ci95": fa["detection_rate_ci95"],
            "fa_target_per_hour": fa["target_per_hour"], "fa_level": fa["level"],
            "detection_rate": m["detection_rate"], "detection_rate_ci95": m["ci95"]["detection_rate"],
            "false_alarms_per_hour": m["false_alarms_per_hour"],
            "false_alarms_per_hour_ub95": m["false_alarms_per_hour_ub95"],
            "delay_s_mean": m["delay_s"]["mean"], "delay_s_median": m["delay_s"]["median"],
            "delay_s_p90": m["delay_s"]["p90"],
            "isolation_accuracy": m["isolation_accuracy"],
            "isolation_accuracy_ci95": m["ci95"]["isolation_accuracy"],
            "correct_diagnosis_rate": m["correct_diagnosis_rate"],
            "correct_diagnosis_rate_ci95": m["ci95"]["correct_diagnosis_rate"],
        })
    by_detection = _ranked(rows, lambda w: _key(w["auc"], w["detection_rate_at_fa"], w["detection_rate"],
                                                delay_s=w["delay_s_mean"]), "detection_rank")
    isolating = _ranked([w for w in rows if w["isolates"]],
                        lambda w: _key(w["correct_diagnosis_rate"], w["auc"], w["detection_rate"],
                                       delay_s=w["delay_s_mean"]), "rank")
    rest = [w for w in by_detection if not w["isolates"]]
    for w in rest:
        w["rank"] = None
    return isolating + rest
