"""The 12 monitored inertial sensors and their index (the paper's order).

The index is the paper's order of the monitored parameter vector θ (eq. 19) and is used
everywhere: labels, verdicts, tables.  ``-1`` means "no fault".

====  =========  ===================================
idx   name       joint-state index (30-state vector)
====  =========  ===================================
0-2   gyro1_xyz  9, 10, 11   (ε of system 1, IMU frame)
3-5   gyro2_xyz  24, 25, 26  (ε of system 2)
6-8   acc1_xyz   12, 13, 14  (∇ of system 1)
9-11  acc2_xyz   27, 28, 29  (∇ of system 2)
====  =========  ===================================
"""

SENSOR_NAMES = (
    "gyro1_x", "gyro1_y", "gyro1_z",
    "gyro2_x", "gyro2_y", "gyro2_z",
    "acc1_x", "acc1_y", "acc1_z",
    "acc2_x", "acc2_y", "acc2_z",
)
N_SENSORS = 12
NO_FAULT = -1

#: position of each monitored parameter θ_i in the 30-state joint vector
STATE_INDEX = (9, 10, 11, 24, 25, 26, 12, 13, 14, 27, 28, 29)


def is_gyro(index: int) -> bool:
    """Whether sensor ``index`` is a gyro.

    Parameters
    ----------
    index : int
        A sensor index (0-11), or :data:`NO_FAULT`.

    Returns
    -------
    bool: True for the six gyros (0-5), False for the accelerometers and for NO_FAULT.
    """
    return 0 <= index < 6


def sensor_index(name: str, field: str = "sensor") -> int:
    """Index of a sensor by name; a clear error names the field and the allowed values."""
    try:
        return SENSOR_NAMES.index(name)
    except ValueError:
        raise ValueError(
            f"{field}: unknown sensor {name!r}; allowed: {', '.join(SENSOR_NAMES)}"
        ) from None


__all__ = ["SENSOR_NAMES", "N_SENSORS", "NO_FAULT", "STATE_INDEX", "is_gyro", "sensor_index"]
