"""The definitions every scorer of a drinsgen dataset shares, beside the format itself.

The names of the 12 sensors and their index (``-1``: no fault, or an alarm that names no
sensor), the per-trajectory verdict record a detector produces, and the paper's
"correct diagnosis".  :mod:`drinsgen.evaluate` scores with these and nothing else of the
generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.sensors import N_SENSORS, NO_FAULT, SENSOR_NAMES, is_gyro, sensor_index


def correct_diagnosis(alarm, n_alarms_pre_onset, isolated, fault_sensor):
    """The paper's "correct diagnosis": a fault run whose first confirmed alarm came after
    the onset (no earlier false alarm) and isolated the faulty sensor.  Arrays of shape (B,)."""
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
#: first passages: 0.1 … 100 times their own threshold, 61 levels (20 per decade; 1 among them)
PASSAGE_LEVELS = np.geomspace(0.1, 100.0, 61)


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


__all__ = ["SENSOR_NAMES", "N_SENSORS", "NO_FAULT", "is_gyro", "sensor_index", "Verdicts",
           "OperatingCurve", "DetectorRecord", "PASSAGE_LEVELS", "correct_diagnosis"]

