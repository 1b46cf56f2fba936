"""Paired comparisons of the detectors of one dataset: the same runs, every pair.

For each pair (A, B), on the runs both were scored on:

* exact McNemar tests (:func:`~.stats.mcnemar_exact`) of correct diagnosis (the fault runs;
  isolating detectors only) and of detection within H at the matched false-alarm rate (the
  positive windows, each detector at its own matched level);
* paired bootstrap intervals (:func:`~.stats.bootstrap_weights`, resampling the positive
  windows, each with its negatives, the same resamples for every detector) of the
  differences A − B in that detection probability (the level chosen again on every
  resample), in the windows' ROC AUC and in the conditional mean delay there;
* Holm's correction (:func:`~.stats.holm`) over the pairs, per test.

A detector's rank is 1 + the number of detectors significantly better than it (Holm-
adjusted p < :data:`~.stats.ALPHA`, better point estimate): detectors that no other beats
share rank 1, and a detector is never ranked below one it does not differ from unless a
third detector beats it and not the other.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from .protocol import at_false_alarm_rate, rates_at, window_auc
from .stats import ALPHA, bootstrap_difference, bootstrap_weights, holm, mcnemar_exact


def _replicates(o: dict, w, target_share: float, weights: np.ndarray) -> dict:
    """(R,) detection probability at p*, its delay and the AUC of one detector on each resample."""
    tpr, fpr, delay = rates_at(o, weights)
    _, t, _, d = at_false_alarm_rate(tpr, fpr, delay, target_share)
    return {"detection": t, "delay_s": d, "auc": window_auc(o, w, weights)}


def compare(detectors: dict[str, dict], target_share: float, resamples: int | None = None) -> dict:
    """Every pair of detectors on the same runs.

    Parameters
    ----------
    detectors : dict
        Name → ``{"isolates", "correct" (F,) bool or None, "windows": window outcomes
        (:func:`~.protocol.window_outcomes`) or None, "detected_at_fa" (P,) bool or None,
        "point": {"detection", "delay_s", "auc"}}`` (:func:`~.metrics.compute_metrics`'s
        ``_paired`` entry), all over the same runs and windows ``"_windows"``.
    target_share : float
        p*, the matched window false-alarm share.
    resamples : int, optional
        Bootstrap resamples (default :data:`~.stats.BOOTSTRAP_RESAMPLES`).

    Returns
    -------
    dict: ``pairs`` (one entry per pair: the McNemar tests with raw and Holm-adjusted
    p-values, the bootstrap differences), ``significantly_better`` (name → the names
    significantly better than it in detection at the matched rate), the same for correct
    diagnosis, and ``n_significant`` per test.
    """
    names = [n for n in detectors if not n.startswith("_")]
    windows = detectors.get("_windows")
    kw = {} if resamples is None else {"resamples": resamples}
    P = 0 if windows is None else len(windows.positives)
    weights = bootstrap_weights(P, **kw) if P else None
    reps = {n: _replicates(detectors[n]["windows"], windows, target_share, weights)
            for n in names if P and detectors[n]["windows"] is not None}
    pairs = []
    for a, b in combinations(names, 2):
        da, db = detectors[a], detectors[b]
        row = {"a": a, "b": b}
        if da["correct"] is not None and db["correct"] is not None:
            row["correct_diagnosis"] = mcnemar_exact(da["correct"], db["correct"])
        if da["detected_at_fa"] is not None and db["detected_at_fa"] is not None:
            row["detection_at_fa"] = mcnemar_exact(da["detected_at_fa"], db["detected_at_fa"])
        if a in reps and b in reps:
            for key in ("detection", "auc", "delay_s"):
                pa, pb = da["point"][key], db["point"][key]
                observed = None if pa is None or pb is None else pa - pb
                row[f"bootstrap_{key}"] = bootstrap_difference(reps[a][key] - reps[b][key], observed)
        pairs.append(row)
    n_sig = {}
    for test in ("correct_diagnosis", "detection_at_fa", "bootstrap_detection", "bootstrap_auc",
                 "bootstrap_delay_s"):
        adjusted = holm([row[test]["p_value"] if test in row else None for row in pairs])
        for row, adj in zip(pairs, adjusted):
            if test in row:
                row[test]["p_holm"] = adj
        n_sig[test] = sum(1 for p in adjusted if p is not None and p < ALPHA)
    return {"pairs": pairs, "alpha": ALPHA, "correction": "Holm", "n_pairs": len(pairs),
            "n_significant": n_sig, "bootstrap_resamples": 0 if weights is None else len(weights),
            "better_detection": _better(pairs, names, "detection_at_fa", detectors,
                                        lambda d: d["point"]["detection"]),
            "better_correct": _better(pairs, names, "correct_diagnosis", detectors,
                                      lambda d: None if d["correct"] is None else float(np.mean(d["correct"]))
                                      if len(d["correct"]) else None)}


def _better(pairs, names, test, detectors, value) -> dict[str, list[str]]:
    """Name → the detectors significantly better than it in ``test`` (Holm-adjusted)."""
    out = {n: [] for n in names}
    for row in pairs:
        t = row.get(test)
        if t is None or t.get("p_holm") is None or t["p_holm"] >= ALPHA:
            continue
        va, vb = value(detectors[row["a"]]), value(detectors[row["b"]])
        if va is None or vb is None or va == vb:
            continue
        winner, loser = (row["a"], row["b"]) if va > vb else (row["b"], row["a"])
        out[loser].append(winner)
    return out


__all__ = ["compare"]
