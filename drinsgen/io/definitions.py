"""The definitions every scorer of a drinsgen dataset shares, beside the format itself.

The names of the 12 sensors and their index (``-1``: no fault, or an alarm that names no
sensor), the per-trajectory verdict record a detector produces, and the paper's
"correct diagnosis".  :mod:`drinsgen.evaluate` scores with these and nothing else of the
generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..model import libm
from ..model.faults import BIAS_UNIT_KINDS, KINDS, MAGNITUDE_UNITS
from ..model.sensors import N_SENSORS, NO_FAULT, SENSOR_NAMES, is_gyro, sensor_index


def correct_diagnosis(alarm, n_alarms_pre_onset, isolated, fault_sensor):
    """The paper's "correct diagnosis": a fault run whose first confirmed alarm came after
    the onset (no earlier false alarm) and isolated the faulty sensor.

    Parameters
    ----------
    alarm : (B,) bool
        Whether a confirmed alarm was raised.
    n_alarms_pre_onset : (B,) int
        Alarms raised before the onset.
    isolated : (B,) int
        The sensor the first alarm isolated (−1: none).
    fault_sensor : (B,) int
        The labelled faulty sensor (−1: fault-free).

    Returns
    -------
    (B,) bool
    """
    return (fault_sensor >= 0) & alarm & (n_alarms_pre_onset == 0) & (isolated == fault_sensor)


@dataclass
class Verdicts:
    """Per-trajectory outcome, numpy arrays of shape (B,) (scores (B, 12))."""

    alarm: np.ndarray
    sensor: np.ndarray
    time_s: np.ndarray
    post_onset_alarm: np.ndarray
    post_onset_sensor: np.ndarray
    post_onset_time_s: np.ndarray
    n_alarms: np.ndarray
    n_alarms_pre_onset: np.ndarray
    score_pre: np.ndarray
    score_post: np.ndarray


@dataclass
class OperatingCurve:
    """First passages of a detector's normalised statistic over a grid of levels, split at
    the labelled onset: what the operating characteristic (mean time between false alarms
    against mean detection delay, swept over the threshold) is computed from.

    The statistic s_k is normalised so that the detector's own alarm is ``s_k > 1``; at a
    level h the detector run with threshold h (× its own) would first alarm at
    ``first_pre_s[:, g]`` before the onset and ``first_post_s[:, g]`` at or after it.

    Attributes
    ----------
    levels : (G,) float64
        Ascending levels h of the normalised statistic.
    first_pre_s : (B, G) float64
        Time (s) of the first sample with s_k > h before the onset; NaN if none.
    first_post_s : (B, G) float64
        Time (s) of the first sample at or after the onset with s_k > h; NaN if none (and
        for fault-free runs).
    """

    levels: np.ndarray
    first_pre_s: np.ndarray
    first_post_s: np.ndarray


#: the levels of the normalised statistic at which the built-in detectors record their
#: first passages: 0.1 … 100 times their own threshold, 61 levels (20 per decade; 1 among
#: them), by the C library's pow (numpy's own on an AVX-512 CPU rounds 5 of them otherwise)
PASSAGE_LEVELS = libm.geomspace(0.1, 100.0, 61)


def first_passages(statistic, time_s, onset_s, levels=PASSAGE_LEVELS):
    """First times a normalised statistic exceeds each level, before and after the onset.

    Parameters
    ----------
    statistic : (B, T) float
        The detector's statistic s_k (alarm iff s_k > 1); NaN counts as no exceedance.
    time_s : (T,) float
        Sample times (s), ascending.
    onset_s : (B,) float
        Labelled onsets (s); NaN or +inf for fault-free runs.
    levels : (G,) float
        Ascending levels h.

    Returns
    -------
    first_pre_s, first_post_s : (B, G) float64
        ``time_s`` of the first k with s_k > h and t_k < onset (resp. t_k ≥ onset); NaN if
        none.  Over consecutive chunks of one run, keep the first non-NaN value
        (:func:`earliest`).
    """
    s = torch.as_tensor(np.asarray(statistic, dtype=np.float64))
    t = np.asarray(time_s, dtype=np.float64)
    onset = np.nan_to_num(np.asarray(onset_s, dtype=np.float64), nan=np.inf)
    lv = torch.as_tensor(np.asarray(levels, dtype=np.float64))
    pre = torch.as_tensor(t[None, :] < onset[:, None])
    s = torch.nan_to_num(s, nan=-np.inf)
    out = []
    for mask in (pre, ~pre):
        # the running maximum is ascending: the first k with max_{j≤k} s_j > h is where a
        # sorted search puts h (right side)
        cm = torch.cummax(torch.where(mask, s, torch.tensor(-np.inf, dtype=s.dtype)), 1).values
        k = torch.searchsorted(cm.contiguous(), lv.expand(s.shape[0], -1).contiguous(), right=True)
        first = np.full(k.shape, np.nan)
        hit = (k < s.shape[1]).numpy()
        first[hit] = t[k.numpy()[hit]]
        out.append(first)
    return out[0], out[1]


def earliest(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Element-wise the earlier of two first-passage arrays (NaN: none yet).

    Parameters
    ----------
    a, b : (B, G) float64
        First-passage times (s), NaN where none, e.g. of consecutive chunks of the same runs.

    Returns
    -------
    (B, G) float64: the earlier where both have one, the one there is, else NaN.
    """
    return np.where(np.isnan(a), b, np.where(np.isnan(b), a, np.minimum(a, b)))


@dataclass
class DetectorRecord:
    """One detector's outcome on a set of runs, as stored under ``/detectors/<name>``.

    ``verdicts`` follow :class:`Verdicts` with ``score_pre`` / ``score_post`` of shape (B,)
    and normalised (the detector alarms when its statistic exceeds 1; the Bayes detectors'
    per-sensor scores become ``max_i score_i / h_i``).  A detector that does not isolate
    reports sensor ``-1`` with its alarms (``isolates = False``).
    """

    name: str
    verdicts: Verdicts
    curve: OperatingCurve | None = None
    isolates: bool = True
    description: str = ""
    #: (B, T) float64: the maximum of the normalised statistic over each stored interval
    #: (the filter steps after ``/time_s[k-1]`` up to ``/time_s[k]``; NaN: no step), what the
    #: time-matched windows of the ROC and the restart protocol are scored on (data version
    #: ≥ 8; None in older files and in predictions files, which bring their own series)
    statistic_max: np.ndarray | None = None


def concatenate_records(records: list[DetectorRecord]) -> DetectorRecord:
    """Records of one detector over consecutive sets of runs (batches, shards) as one record:
    the verdicts and first passages concatenated, the curve kept only if every part has one
    (and the interval maxima likewise).

    Parameters
    ----------
    records : list of DetectorRecord
        One detector's records over consecutive sets of runs, in order (at least one); the
        name, ``isolates``, description and curve levels are taken from the first.

    Returns
    -------
    DetectorRecord: over all their runs.
    """
    r0 = records[0]
    v = Verdicts(*(np.concatenate([getattr(r.verdicts, k) for r in records])
                   for k in Verdicts.__dataclass_fields__))
    curve = None
    if all(r.curve is not None for r in records):
        curve = OperatingCurve(r0.curve.levels, np.concatenate([r.curve.first_pre_s for r in records]),
                               np.concatenate([r.curve.first_post_s for r in records]))
    series = None
    if all(r.statistic_max is not None for r in records):
        series = np.concatenate([r.statistic_max for r in records])
    return DetectorRecord(r0.name, v, curve, r0.isolates, r0.description, series)


def interval_index(grid_s: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """The stored interval of each time: k such that ``grid_s[k-1] < t ≤ grid_s[k]``
    (``grid_s[-1]`` read as −∞), ``len(grid_s)`` past the last stored sample.

    Parameters
    ----------
    grid_s : (T,) float
        Stored sample times (s), ascending: ``/time_s``, each the end of its interval.
    t_s : (n,) float
        Times (s) to place.

    Returns
    -------
    (n,) int64 in [0, T].
    """
    return np.searchsorted(np.asarray(grid_s, np.float64), np.asarray(t_s, np.float64), side="left")


def interval_max(values: np.ndarray, t_s: np.ndarray, grid_s: np.ndarray) -> np.ndarray:
    """The maximum of a series over each stored interval (:func:`interval_index`).

    Parameters
    ----------
    values : (B, n) float
        The series at times ``t_s``; NaN: no value.
    t_s : (n,) float
        Its sample times (s), ascending.
    grid_s : (T,) float
        The stored sample times (s), each the end of its interval.

    Returns
    -------
    (B, T) float64: per interval the largest value of the samples in it, NaN where it holds
    none (samples after the last stored time are left out).
    """
    v = torch.as_tensor(np.asarray(values, dtype=np.float64))
    T = len(grid_s)
    k = torch.as_tensor(interval_index(grid_s, t_s))
    keep = k < T
    out = torch.full((v.shape[0], T + 1), -np.inf, dtype=torch.float64)
    out.scatter_reduce_(1, torch.where(keep, k, T).expand(v.shape[0], -1),
                        torch.nan_to_num(v, nan=-np.inf), "amax", include_self=True)
    out = out[:, :T].numpy()
    out[np.isneginf(out)] = np.nan
    return out


__all__ = ["SENSOR_NAMES", "N_SENSORS", "NO_FAULT", "is_gyro", "sensor_index", "KINDS",
           "BIAS_UNIT_KINDS", "MAGNITUDE_UNITS", "Verdicts",
           "OperatingCurve", "DetectorRecord", "PASSAGE_LEVELS", "correct_diagnosis", "first_passages", "earliest", "concatenate_records",
           "interval_index", "interval_max"]

