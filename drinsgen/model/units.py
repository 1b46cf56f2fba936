"""Unit conversions between the user-facing units and SI.

User-facing units: gyro drift deg/h, angle random walk deg/√h,
accelerometer bias µg, accelerometer noise µg/√Hz, angles deg or arcsec, time s.
Internally everything is SI (rad, rad/s, m/s², s).

The ``g`` used for µg is the standard gravity ``G0 = 9.80665 m/s²`` (not local gravity),
so that a bias in µg means the same acceleration at every latitude.
"""

import math

G0 = 9.80665  # m/s², standard gravity, used only for the µg unit
DEG = math.pi / 180.0
ARCSEC = DEG / 3600.0
HOUR = 3600.0

DPH = DEG / HOUR  # 1 deg/h in rad/s = 4.8481e-6
DPSH = DEG / math.sqrt(HOUR)  # 1 deg/√h in rad/√s = 2.9089e-4
UG = 1e-6 * G0  # 1 µg in m/s²
UG_PER_SQRT_HZ = UG  # 1 µg/√Hz in (m/s²)/√Hz = m/s/√s


#: (12,) the SI value of one user unit of each sensor's bias, in the sensor order of
#: :mod:`drinsgen.model.sensors` (gyro1 x y z, gyro2 x y z, acc1 x y z, acc2 x y z):
#: 1 °/h for the gyros, 1 µg for the accelerometers.  The filter works and outputs in SI;
#: this is the one conversion of its bias estimates to the units that are stored and that
#: the diagnosis thresholds are written in.
SENSOR_UNIT_SI = (DPH,) * 6 + (UG,) * 6


def sensor_unit_si(like):
    """:data:`SENSOR_UNIT_SI` as a tensor.

    Parameters
    ----------
    like : torch.Tensor
        Any tensor on the device the result should live on.

    Returns
    -------
    (12,) float64 tensor on ``like``'s device: rad/s per °/h for the gyros, m/s² per µg for
    the accelerometers.
    """
    import torch
    return torch.tensor(SENSOR_UNIT_SI, dtype=torch.float64, device=like.device)


__all__ = ["ARCSEC", "DPH", "DPSH", "UG", "UG_PER_SQRT_HZ", "SENSOR_UNIT_SI", "sensor_unit_si"]
