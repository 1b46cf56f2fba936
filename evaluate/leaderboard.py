"""Ranking the detectors of one dataset, by their paired comparisons on the same runs.

Two rankings (:mod:`.pairwise` forms the tests):

* ``detection_rank``, every detector, detection-only ones included: by the **detection
  probability within H at the matched false-alarm rate r*** (the time-matched windows of
  :mod:`.protocol`: a clock scores its false-alarm share, at most 1 − exp(−r* H)), rank
  = 1 + the number of detectors whose detection there is significantly higher (exact
  McNemar on the positive windows, Holm-corrected); a detector without a statistic is
  ranked on its one operating point, as any other;
* ``rank``, the isolating detectors: by **correct diagnosis** (the paper's, first-alarm
  protocol), rank = 1 + the number significantly better (exact McNemar on the fault runs,
  Holm-corrected).

The table is ordered by ``detection_rank``; within a rank by the point estimate, then the
shorter conditional mean delay there, then the first-alarm detection rate and the fewer
false alarms per hour, then correct diagnosis, then the name.  A detector scored without the windows (a dataset of data
version < 8) has no detection rank.
"""

from __future__ import annotations


def _row(name: str, m: dict) -> dict:
    roc = m["roc"]["overall"]
    fa = m["detection_at_false_alarm_rate"]
    rs = m.get("restart") or {}
    return {
        "detector": name, "isolates": m["isolates"], "description": m.get("description", ""),
        "detection_rate_at_fa": fa.get("detection_rate"), "detection_rate_at_fa_ci95": fa.get("detection_rate_ci95"),
        "delay_s_at_fa": fa.get("delay_s_mean"), "fa_target_per_hour": fa.get("target_per_hour"),
        "fa_level": fa.get("level"), "horizon_s": m.get("horizon_s"),
        "auc": m["auc"], "partial_auc_fpr_0_01": roc.get("partial_auc_fpr_0_01"),
        "partial_auc_fpr_0_1": roc.get("partial_auc_fpr_0_1"),
        "detection_rate": m["detection_rate"], "detection_rate_ci95": m["ci95"]["detection_rate"],
        "false_alarms_per_hour": m["false_alarms_per_hour"],
        "false_alarms_per_hour_ub95": m["false_alarms_per_hour_ub95"],
        "delay_s_mean": m["delay_s"]["mean"], "delay_s_median": m["delay_s"]["median"],
        "delay_s_p90": m["delay_s"]["p90"],
        "restart_detection_rate": rs.get("detection_rate"), "restart_arl_h": rs.get("arl_false_alarm_h"),
        "restart_false_alarms_per_hour": rs.get("false_alarms_per_hour"),
        "isolation_accuracy": m["isolation_accuracy"],
        "isolation_accuracy_ci95": m["ci95"]["isolation_accuracy"],
        "correct_diagnosis_rate": m["correct_diagnosis_rate"],
        "correct_diagnosis_rate_ci95": m["ci95"]["correct_diagnosis_rate"],
    }


def _order(value, delay):
    """Sort key: ``value`` descending, then ``delay`` ascending; None last in each."""
    return ((value is None, -(value or 0.0)), (delay is None, delay or 0.0))


def leaderboard(detectors: dict[str, dict], comparisons: dict | None = None) -> list[dict]:
    """One row per detector, ordered by ``detection_rank`` (the headline; see the module
    docstring), each isolating detector also with its ``rank`` by correct diagnosis.

    Parameters
    ----------
    detectors : dict
        Detector name → its metrics (:func:`~drinsgen.evaluate.metrics.compute_metrics`).
    comparisons : dict, optional
        :func:`~drinsgen.evaluate.pairwise.compare` of the same detectors; without it no
        detector is significantly better than another and every rank is 1.

    Returns
    -------
    list of dict: the leaderboard columns of each detector, with ``rank``,
    ``detection_rank`` and ``beaten_by`` (the detectors significantly better in detection
    at the matched rate).
    """
    better_det = (comparisons or {}).get("better_detection", {})
    better_cor = (comparisons or {}).get("better_correct", {})
    rows = [_row(name, m) for name, m in detectors.items()]
    for w in rows:
        name = w["detector"]
        w["beaten_by"] = sorted(better_det.get(name, []))
        w["detection_rank"] = None if w["detection_rate_at_fa"] is None else 1 + len(w["beaten_by"])
        w["rank"] = 1 + len(better_cor.get(name, [])) if w["isolates"] and w["correct_diagnosis_rate"] is not None \
            else None
    return sorted(rows, key=lambda w: (w["detection_rank"] is None, w["detection_rank"] or 0,
                                       _order(w["detection_rate_at_fa"], w["delay_s_at_fa"]),
                                       _order(w["detection_rate"], w["false_alarms_per_hour"]),
                                       _order(w["correct_diagnosis_rate"], w["delay_s_mean"]), w["detector"]))


__all__ = ["leaderboard"]
