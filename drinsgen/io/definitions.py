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


__all__ = ["SENSOR_NAMES", "N_SENSORS", "NO_FAULT", "is_gyro", "sensor_index", "Verdicts",
           "correct_diagnosis"]

