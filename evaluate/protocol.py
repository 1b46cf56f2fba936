"""The scoring protocols of quickest change detection, on one detector's alarms.

Every detector reaches the scorer in the same two forms, whatever its source (a built-in
record, a ``drinsgen-detect`` record file, a predictions file):

* its **first alarm** per run (time, sensor: the :class:`~drinsgen.io.definitions.Verdicts`),
  exact in time;
* its **statistic per stored interval**, S (B, T): the maximum of its normalised statistic
  (alarm iff > 1) over each interval (``/time_s[k-1]``, ``/time_s[k]``] of the dataset
  (``statistic_max``; a predictions file's score reduced the same way, or, without a score,
  2 in every interval that holds one of its alarms and 0 elsewhere).

The conventions (Basseville & Nikiforov 1993, ch. 4; Lorden 1971; the DX competitions'
scenario rules): an alarm raised before the onset is a false alarm and never a detection;
a detection is an alarm *raised* at or after the onset, within the horizon H after it;
delays are conditional on detection.

* **First alarm** (the paper's and the DX competitions'): a run's first alarm decides it.
  Before the onset: a false positive (the run counts as not detected, whatever follows);
  within [onset, onset + H]: a detection, its delay the alarm's time − onset; otherwise
  missed.  The false-alarm rate is the runs whose first alarm precedes their onset over
  the time on test before it (Σ min(first alarm, exposure)), the maximum-likelihood rate
  of an exponential time to false alarm with the quiet runs censored.  The paper's
  correct diagnosis and Table 2 are of this protocol.
* **Restart**: after each alarm the test is re-armed.  At the interval resolution of S an
  alarm is raised in interval k when S_k > 1 ≥ S_{k−1}: a detector is re-armed when its
  alarm clears (the built-in CUSUM restarts its sums at each alarm, the windowed tests
  clear by themselves).  The false alarms are the alarms raised before the onset; the ARL
  to false alarm is the pre-onset time not in alarm over their number; the detection is the
  first alarm raised in the window of H after the onset.
* **Time-matched windows** (the ROC and the ranking on equal footing): for each fault run
  j, the window of H after its onset is a positive; the same span of up to
  :data:`MAX_NEGATIVES` other runs that are fault-free over it (fault-free runs, fault runs
  whose onset comes after it), chosen at random with a seed of the run's trajectory index,
  are its negatives.  Positives and negatives are windows of the same length at the same
  times, so a statistic that depends on time alone (a clock) is equally likely above a
  level in both: its ROC is the diagonal.  At each level h of S: TPR(h), the share of
  positive windows in which an alarm is raised, FPR(h), the mean over positives of the
  share of their negatives in which one is; the detection probability at a false-alarm
  rate r* is the largest TPR(h) with FPR(h) ≤ 1 − exp(−r* H) (the probability that a
  Poisson stream of false alarms at r* puts one in a window), with the mean delay there.
  The ROC itself is of the window maxima (a threshold on max S over the window), scored
  over the positive windows and their negatives weighted 1 / (their number).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from sklearn.metrics import auc as _trapezoid_auc
from sklearn.metrics import roc_auc_score, roc_curve

from drinsgen.io.definitions import interval_index

#: the default horizon H (s): detections within it, and the windows' length.  Every
#: benchmark tier leaves at least 4 h after its latest onset (mini: onsets ≤ 8 h of 12 h;
#: full: ≤ 48 h of 72 h), so no fault run's window is cut short by the end of its run
DEFAULT_HORIZON_S = 4 * 3600.0
#: the most negatives of one positive window (more cost time and add little)
MAX_NEGATIVES = 64
#: the most levels of S at which the window curves are evaluated (quantiles of the values)
MAX_LEVELS = 256
#: the default false-alarm rate r* (per hour) of the ranking quantity
DEFAULT_FALSE_ALARMS_PER_HOUR = 0.01


@dataclass(frozen=True)
class Runs:
    """What the labels and the dataset's time axis say of the runs (never a detector's).

    Attributes
    ----------
    onset_s : (B,) float64
        Labelled onsets (s); +inf for a fault-free run.
    fault : (B,) bool
        The run has a fault.
    grid_s : (T,) float64
        The stored sample times (s), each the end of its interval.
    duration_s : float
        The runs' length (s).
    trajectory_index : (B,) int64
        Global trajectory indices (the seeds of the negatives' draw).
    """

    onset_s: np.ndarray
    fault: np.ndarray
    grid_s: np.ndarray
    duration_s: float
    trajectory_index: np.ndarray

    @property
    def exposure_s(self) -> np.ndarray:
        """(B,) pre-onset time (s): the onset for a fault run, the duration for a fault-free one."""
        return np.where(self.fault, self.onset_s, self.duration_s)

    @property
    def interval_s(self) -> np.ndarray:
        """(T,) each stored interval's length (s)."""
        return np.diff(self.grid_s, prepend=0.0)


def window_bounds(runs: Runs, horizon_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(B,) first and one-past-last interval [k0, k1) of the window of H after each onset:
    the interval holding the onset, up to the last one ending by onset + H (k0 = k1 = T for
    fault-free runs)."""
    onset = np.where(runs.fault, runs.onset_s, np.inf)
    k0 = interval_index(runs.grid_s, np.where(runs.fault, onset, runs.grid_s[-1] + 1.0))
    k1 = np.searchsorted(runs.grid_s, np.where(runs.fault, onset + horizon_s, np.inf), side="right")
    return k0.astype(np.int64), np.maximum(k1, k0).astype(np.int64)


# --- first-alarm protocol ------------------------------------------------------------------

def first_alarm(verdicts, runs: Runs, horizon_s: float) -> dict:
    """Per run, the first-alarm protocol from the exact first alarm.

    Parameters
    ----------
    verdicts : Verdicts
        (B,) ``alarm``, ``time_s`` (s), ``sensor`` of each run's first alarm.
    runs : Runs
    horizon_s : float
        H (s).

    Returns
    -------
    dict of (B,) arrays: ``false_alarm`` (the first alarm precedes the onset), ``detected``
    (the first alarm in [onset, onset + H], fault runs only), ``late`` (after onset + H),
    ``delay_s`` (time − onset where detected, NaN elsewhere), ``time_on_test_s``
    (min(first alarm, exposure)), ``sensor``, ``time_s``, ``alarm``.
    """
    alarm = np.asarray(verdicts.alarm, bool)
    t = np.asarray(verdicts.time_s, np.float64)
    exposure = runs.exposure_s
    false = alarm & (t < runs.onset_s)  # every alarm of a fault-free run (onset +inf)
    after = alarm & runs.fault & (t >= runs.onset_s)
    detected = after & (t - runs.onset_s <= horizon_s)
    return {"alarm": alarm, "time_s": t, "sensor": np.asarray(verdicts.sensor, np.int64),
            "false_alarm": false, "detected": detected, "late": after & ~detected,
            "delay_s": np.where(detected, t - runs.onset_s, np.nan),
            "time_on_test_s": np.where(false, t, exposure)}


# --- restart protocol ------------------------------------------------------------------------

def raised(S: np.ndarray, level: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Alarm state and alarms raised per interval at a level of the statistic.

    Parameters
    ----------
    S : (B, T) float
        The statistic's maximum per interval (NaN: no value, not in alarm).
    level : float
        h; in alarm iff S_k > h.

    Returns
    -------
    on, rising : (B, T) bool
        In alarm; an alarm raised (S_k > h ≥ S_{k−1}, the run starting quiet).
    """
    on = np.nan_to_num(np.asarray(S, np.float64), nan=-np.inf) > level
    before = np.concatenate([np.zeros((on.shape[0], 1), bool), on[:, :-1]], 1)
    return on, on & ~before


def restart(S: np.ndarray, runs: Runs, horizon_s: float) -> dict:
    """Per run, the restart protocol at the detector's own threshold (S > 1).

    Returns
    -------
    dict of (B,) arrays: ``n_false`` (alarms raised in the intervals wholly before the
    onset), ``quiet_s`` (pre-onset time not in alarm), ``alarm_at_onset`` (the alarm on in
    the last interval before the onset's: a standing false alarm the fault arrives in),
    ``detected`` (an alarm raised in the window of H after the onset), ``delay_s`` (the end
    of that alarm's interval − onset; NaN where not detected).
    """
    on, rising = raised(S, 1.0)
    grid = runs.grid_s
    k0, k1 = window_bounds(runs, horizon_s)
    k = np.arange(len(grid))[None, :]
    pre = k < k0[:, None]  # the intervals before the onset's (all of a fault-free run's)
    window = (k >= k0[:, None]) & (k < k1[:, None])
    hit = rising & window
    detected = hit.any(1) & runs.fault
    first = np.argmax(hit, 1)
    before = np.clip(k0 - 1, 0, None)
    return {"n_false": (rising & pre).sum(1), "quiet_s": ((~on & pre) * runs.interval_s[None, :]).sum(1),
            "alarm_at_onset": runs.fault & (k0 > 0) & on[np.arange(len(k0)), before],
            "detected": detected, "delay_s": np.where(detected, grid[first] - runs.onset_s, np.nan)}


# --- time-matched windows ------------------------------------------------------------------

@dataclass(frozen=True)
class Windows:
    """The positive windows and their time-matched negatives (the same for every detector
    of a dataset: they depend on the labels only).

    Attributes
    ----------
    positives : (P,) int64
        Run positions of the fault runs with at least one negative.
    k0, k1 : (P,) int64
        Their windows' interval range [k0, k1).
    negatives : (P, K) int64
        Run positions of each positive's negatives over the same intervals; −1 pads.
    horizon_s : float
        H (s), the windows' length.
    """

    positives: np.ndarray
    k0: np.ndarray
    k1: np.ndarray
    negatives: np.ndarray
    horizon_s: float

    @property
    def n_negatives(self) -> np.ndarray:
        """(P,) negatives per positive."""
        return (self.negatives >= 0).sum(1)


def matched_windows(runs: Runs, horizon_s: float, max_negatives: int = MAX_NEGATIVES) -> Windows:
    """The positive windows of H after each onset and, for each, up to ``max_negatives``
    other runs that are fault-free over the same span (fault-free, or their onset after
    its end), drawn without replacement with the seed (positive's trajectory index)."""
    k0, k1 = window_bounds(runs, horizon_s)
    end_s = runs.onset_s + horizon_s
    pos, negs = [], []
    for j in np.flatnonzero(runs.fault):
        valid = np.flatnonzero(~runs.fault | (runs.onset_s > end_s[j]))
        valid = valid[valid != j]
        if not len(valid):
            continue
        if len(valid) > max_negatives:
            rng = np.random.default_rng([int(runs.trajectory_index[j]), 0x6E6567])
            valid = np.sort(rng.choice(valid, max_negatives, replace=False))
        pos.append(j)
        negs.append(np.pad(valid, (0, max_negatives - len(valid)), constant_values=-1))
    pos = np.asarray(pos, np.int64)
    negatives = np.asarray(negs, np.int64).reshape(len(pos), max_negatives) if negs else \
        np.zeros((0, max_negatives), np.int64)
    return Windows(pos, k0[pos], k1[pos], negatives, float(horizon_s))


def _window_values(S: np.ndarray, w: Windows) -> np.ndarray:
    """(P, 1 + K, L + 1): per positive, its own run (column 0) and its negatives, over the
    interval before its window (first) and the window's L intervals; −inf where there is
    no value (NaN, before the run, past the window, a pad)."""
    S = np.nan_to_num(np.asarray(S, np.float64), nan=-np.inf)
    L = int((w.k1 - w.k0).max()) if len(w.k0) else 0
    cols = w.k0[:, None] - 1 + np.arange(L + 1)[None, :]  # (P, L+1)
    inside = (cols >= 0) & (cols < w.k1[:, None])
    rows = np.concatenate([w.positives[:, None], w.negatives], 1)  # (P, 1+K)
    x = S[np.clip(rows, 0, None)[:, :, None], np.clip(cols, 0, S.shape[1] - 1)[:, None, :]]
    keep = inside[:, None, :] & (rows >= 0)[:, :, None]
    return np.where(keep, x, -np.inf)


def levels_of(x: np.ndarray) -> np.ndarray:
    """(G,) ascending levels at which the window curves are read: the values of S in the
    windows (their quantiles when more than :data:`MAX_LEVELS`), 1 (the detector's own
    threshold) and a level above every value (where no window alarms)."""
    v = np.unique(x[np.isfinite(x)])
    if len(v) > MAX_LEVELS:
        v = np.unique(np.quantile(v, np.linspace(0.0, 1.0, MAX_LEVELS), method="lower"))
    top = (v.max() if len(v) else 1.0)
    return np.unique(np.concatenate([v, [1.0, max(top, 1.0) * 2.0 + 1.0]]))


def window_outcomes(S: np.ndarray, runs: Runs, w: Windows) -> dict:
    """The time-matched windows of one detector, per positive and level.

    At level h an alarm is raised in interval k when S_{k−1} ≤ h < S_k: for each interval
    of a window the levels [S_{k−1}, S_k) (found by a sorted search) are those at which it
    raises one.

    Returns
    -------
    dict: ``levels`` (G,); ``detected`` (P, G) bool, an alarm raised in the positive's
    window; ``delay_s`` (P, G), the end of the first such interval − onset (NaN: none);
    ``false_share`` (P, G), the share of its negatives with an alarm raised in the same
    span; ``max_positive`` (P,) and ``max_negative`` (P, K), the windows' maxima of S
    (−inf: no value; pads −inf, masked by ``w.negatives``).
    """
    x = _window_values(S, w)
    P, C, L1 = x.shape
    levels = levels_of(x)
    G = len(levels)
    lo = np.searchsorted(levels, x[:, :, :-1], side="left")  # first level ≥ S_{k−1}
    hi = np.searchsorted(levels, x[:, :, 1:], side="left")   # first level ≥ S_k
    hi = np.maximum(hi, lo)
    # +1 at lo, −1 at hi along the level axis: the cumulative sum counts the alarms
    # raised in the window at each level
    count = torch.zeros(P * C, G + 1, dtype=torch.int32)
    flat_lo = torch.as_tensor(lo.reshape(P * C, -1))
    flat_hi = torch.as_tensor(hi.reshape(P * C, -1))
    ones = torch.ones_like(flat_lo, dtype=torch.int32)
    count.scatter_add_(1, flat_lo, ones).scatter_add_(1, flat_hi, -ones)
    any_raised = (torch.cumsum(count, 1)[:, :G] > 0).numpy().reshape(P, C, G)
    valid = np.concatenate([np.ones((P, 1), bool), w.negatives >= 0], 1)
    n_neg = np.maximum(valid[:, 1:].sum(1), 1)
    false_share = (any_raised[:, 1:] & valid[:, 1:, None]).sum(1) / n_neg[:, None]
    # the first interval of a positive's window that raises an alarm at each level
    g = np.arange(G)[None, None, :]
    covers = (g >= lo[:, 0, :, None]) & (g < hi[:, 0, :, None])  # (P, L, G)
    first = np.argmax(covers, 1)  # (P, G): column in the window (+1 in x's time axis)
    end_col = w.k0[:, None] + first  # x column c ↔ interval k0 − 1 + c, c = first + 1
    grid = runs.grid_s
    delay = grid[np.clip(end_col, 0, len(grid) - 1)] - runs.onset_s[w.positives][:, None]
    detected = any_raised[:, 0]
    wmax = x[:, :, 1:].max(2)
    return {"levels": levels, "detected": detected, "delay_s": np.where(detected, delay, np.nan),
            "false_share": false_share, "max_positive": wmax[:, 0], "max_negative": wmax[:, 1:]}


def rates_at(o: dict, weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R, G) TPR, FPR and mean delay per level under positive weights (R, P) (a bootstrap
    resample's multiplicities; default each positive once)."""
    P = o["detected"].shape[0]
    wts = np.ones((1, P)) if weights is None else np.atleast_2d(weights)
    total = wts.sum(1, keepdims=True)
    det = o["detected"].astype(np.float64)
    tpr = wts @ det / total
    fpr = wts @ o["false_share"] / total
    hits = wts @ det
    dsum = wts @ np.nan_to_num(o["delay_s"], nan=0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        delay = np.where(hits > 0, dsum / hits, np.nan)
    return tpr, fpr, delay


def false_share_target(target_per_hour: float, horizon_s: float) -> float:
    """The window false-alarm share p* = 1 − exp(−r* H) matched to a rate r* (per hour)."""
    return float(1.0 - np.exp(-target_per_hour * horizon_s / 3600.0))


def at_false_alarm_rate(tpr: np.ndarray, fpr: np.ndarray, delay: np.ndarray, target_share: float):
    """Per row (resample): the level with the largest TPR among those with FPR ≤ p* (the
    shorter delay among equals), its index, TPR, FPR and delay.  A level above every value
    is always among them (TPR = FPR = 0), so the answer is always defined."""
    tpr, fpr, delay = np.atleast_2d(tpr), np.atleast_2d(fpr), np.atleast_2d(delay)
    ok = fpr <= target_share + 1e-12
    best = np.where(ok, tpr, -1.0).max(1, keepdims=True)
    tied = ok & (tpr == best)
    d = np.where(tied, np.nan_to_num(delay, nan=np.inf), np.inf)
    # the shortest delay among the levels of the largest TPR; without one (TPR 0), the lowest
    g = np.where(np.isfinite(d).any(1), d.argmin(1), tied.argmax(1))
    r = np.arange(len(g))
    return g, tpr[r, g], fpr[r, g], delay[r, g]


def window_auc(o: dict, w: Windows, weights: np.ndarray | None = None) -> np.ndarray:
    """(R,) the ROC AUC of the window maxima: positives against their negatives weighted
    1 / (their number) (each positive's share of negative weight equal), ties counted ½,
    under positive weights (R, P) (default one each).  A pure function of time scores ½."""
    pos = o["max_positive"]
    neg = o["max_negative"]
    valid = w.negatives >= 0
    k = np.maximum(valid.sum(1), 1)
    nw = np.where(valid, 1.0 / k[:, None], 0.0)  # (P, K)
    flat_neg, flat_w = neg[valid], nw[valid]
    owner = np.broadcast_to(np.arange(len(pos))[:, None], neg.shape)[valid]
    order = np.argsort(flat_neg, kind="stable")
    sneg = flat_neg[order]
    below = np.searchsorted(sneg, pos, side="left")
    equal_end = np.searchsorted(sneg, pos, side="right")
    wts = np.ones((1, len(pos))) if weights is None else np.atleast_2d(weights)
    out = np.empty(len(wts))
    for r0 in range(0, len(wts), 64):  # cumulative negative weight per resample, in blocks
        wr = wts[r0:r0 + 64]
        cw = np.concatenate([np.zeros((len(wr), 1)), np.cumsum(wr[:, owner[order]] * flat_w[order], 1)], 1)
        lower = cw[:, below]
        ties = cw[:, equal_end] - lower
        num = (wr * (lower + 0.5 * ties)).sum(1)
        den = wr.sum(1) * cw[:, -1]
        out[r0:r0 + 64] = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
    return out


def window_roc(o: dict, w: Windows, mask: np.ndarray | None = None) -> dict:
    """The ROC of the window maxima over the positives ``mask`` (P,) (default all), with
    scikit-learn: curve, AUC and the partial AUCs up to FPR 0.01 and 0.1 (McClish-
    standardised, 0.5 chance); None where there is no positive."""
    sel = np.ones(len(o["max_positive"]), bool) if mask is None else np.asarray(mask, bool)
    valid = (w.negatives >= 0) & sel[:, None]
    k = np.maximum(valid.sum(1), 1)
    y = np.concatenate([np.ones(int(sel.sum())), np.zeros(int(valid.sum()))])
    s = np.concatenate([o["max_positive"][sel], o["max_negative"][valid]])
    wt = np.concatenate([np.ones(int(sel.sum())), np.broadcast_to(1.0 / k[:, None], valid.shape)[valid]])
    out = {"n_positive": int(sel.sum()), "n_negative": int(valid.sum()), "horizon_s": w.horizon_s}
    if sel.any() and valid.any():  # the detector's own threshold: window maximum > 1
        out["operating_point"] = {"threshold": 1.0, "tpr": float((o["max_positive"][sel] > 1.0).mean()),
                                  "fpr": float(((o["max_negative"] > 1.0) * np.where(valid, 1.0 / k[:, None], 0.0))
                                               .sum() / sel.sum())}
    if not sel.any() or not valid.any():
        return out | {"auc": None, "partial_auc_fpr_0_1": None, "partial_auc_fpr_0_01": None,
                      "fpr": [], "tpr": [], "thresholds": [], "note": "no positive window with a negative"}
    finite = s[np.isfinite(s)]
    s = np.where(np.isfinite(s), s, (finite.min() - 1.0) if len(finite) else 0.0)
    fpr, tpr, thr = roc_curve(y, s, sample_weight=wt)
    out.update(auc=float(_trapezoid_auc(fpr, tpr)), fpr=fpr.tolist(), tpr=tpr.tolist(),
               thresholds=[float(t) if np.isfinite(t) else None for t in thr])
    for key, max_fpr in (("partial_auc_fpr_0_1", 0.1), ("partial_auc_fpr_0_01", 0.01)):
        try:
            out[key] = float(roc_auc_score(y, s, max_fpr=max_fpr, sample_weight=wt))
        except ValueError:
            out[key] = None
    return out


__all__ = ["DEFAULT_HORIZON_S", "DEFAULT_FALSE_ALARMS_PER_HOUR", "MAX_NEGATIVES", "Runs", "Windows",
           "window_bounds", "first_alarm", "raised", "restart", "matched_windows", "window_outcomes",
           "levels_of", "rates_at", "false_share_target", "at_false_alarm_rate", "window_auc",
           "window_roc"]
