"""IMU error models per system and axis.

For each of the 12 sensors (gyros in deg/h, accelerometers in µg):

* a **residual bias** left after the 6 h fine alignment: a random constant drawn per
  trajectory, N(0, residual²);
* **bias instability**: a first-order Gauss-Markov process,
  b_{k+1} = e^{-dt/τ} b_k + w_k, Var(w) = σ²(1 - e^{-2dt/τ}), started in its stationary law;
* **angle random walk** (gyro, deg/√h) and **velocity random walk** (accelerometer noise,
  µg/√Hz): white noise whose increment over dt has std N √dt.

The ``paper`` grade is the paper's Table 1 (laser gyro, quartz accelerometer): bias
stability 0.003 deg/h and 20 µg (used both as the residual-bias spread and as the
instability σ), ARW 0.0005 deg/√h, accelerometer noise 10 µg/√Hz.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import libm
from .limits import require_positive
from .units import DPH, DPSH, UG, UG_PER_SQRT_HZ


@dataclass(frozen=True)
class ImuGrade:
    """The error budget of one grade of IMU, per axis, in the units of the names (the paper's
    Table 1 by default)."""

    name: str = "paper"
    #: left by the fine alignment: a random constant per run (1 σ)
    gyro_residual_bias_dph: float = 0.003
    #: bias instability: a first-order Gauss-Markov process of this σ ...
    gyro_instability_dph: float = 0.003
    #: ... and this correlation time
    gyro_correlation_s: float = 3600.0
    #: angle random walk
    gyro_arw_dpsh: float = 0.0005
    acc_residual_bias_ug: float = 20.0
    acc_instability_ug: float = 20.0
    acc_correlation_s: float = 3600.0
    #: velocity random walk, as a white-noise density
    acc_noise_ug_per_sqrt_hz: float = 10.0
    noise: bool = True  # False: deterministic errors only (no random walks, no instability)

    def validate(self) -> None:
        """Check the fields; ``ValueError`` names the offending ``imu.*`` field."""
        for field in ("gyro_residual_bias_dph", "gyro_instability_dph", "gyro_arw_dpsh",
                      "acc_residual_bias_ug", "acc_instability_ug", "acc_noise_ug_per_sqrt_hz"):
            require_positive(f"imu.{field}", getattr(self, field), or_zero=True)
        for field in ("gyro_correlation_s", "acc_correlation_s"):
            require_positive(f"imu.{field}", getattr(self, field))

    # SI views, per sensor in the 12-sensor order (gyro1, gyro2, acc1, acc2)
    def _per_sensor(self, gyro_value, acc_value) -> np.ndarray:
        return np.array([gyro_value] * 6 + [acc_value] * 6, dtype=np.float64)

    @property
    def residual_bias_si(self) -> np.ndarray:
        """(12,) float64: 1-σ residual bias per sensor, rad/s (gyros), m/s² (accelerometers)."""
        return self._per_sensor(self.gyro_residual_bias_dph * DPH, self.acc_residual_bias_ug * UG)

    @property
    def instability_si(self) -> np.ndarray:
        """(12,) float64: Gauss-Markov σ per sensor, rad/s and m/s² (zeros if not ``noise``)."""
        s = self._per_sensor(self.gyro_instability_dph * DPH, self.acc_instability_ug * UG)
        return s if self.noise else 0.0 * s

    @property
    def correlation_s(self) -> np.ndarray:
        """(12,) float64: Gauss-Markov correlation time τ per sensor (s)."""
        return self._per_sensor(self.gyro_correlation_s, self.acc_correlation_s)

    @property
    def white_density_si(self) -> np.ndarray:
        """ARW (rad/√s) for the 6 gyros, VRW (m/s/√s) for the 6 accelerometers.

        Returns
        -------
        (12,) float64: white-noise density N per sensor (zeros if not ``noise``).
        """
        s = self._per_sensor(self.gyro_arw_dpsh * DPSH, self.acc_noise_ug_per_sqrt_hz * UG_PER_SQRT_HZ)
        return s if self.noise else 0.0 * s

    def gauss_markov_coefficients(self, dt_s: float):
        """(a, q): b_{k+1} = a b_k + q n_k with n_k ~ N(0, 1), per sensor.

        Parameters
        ----------
        dt_s : float
            Step of the process (s).

        Returns
        -------
        a : (12,) float64
            e^{-dt/τ}.
        q : (12,) float64
            σ √(1 − a²), rad/s (gyros) and m/s² (accelerometers).
        """
        a = libm.exp(-dt_s / self.correlation_s)
        q = self.instability_si * np.sqrt(1.0 - a * a)
        return a, q

    def draw_initial(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Residual constant bias and the Gauss-Markov start value for one trajectory (SI).

        Parameters
        ----------
        rng : numpy.random.Generator
            The trajectory's stream; 24 standard normals are drawn from it.

        Returns
        -------
        residual, gm0 : (12,) float64
            Per sensor, rad/s (gyros) and m/s² (accelerometers).
        """
        residual = self.residual_bias_si * rng.standard_normal(12)
        gm0 = self.instability_si * rng.standard_normal(12)
        return residual, gm0


def random_walk_variance_si(grade: ImuGrade) -> np.ndarray:
    """Spectral density (per s) of the random walk matching the Gauss-Markov instability,
    2σ²/τ, used as the filter's process noise on the bias states.

    Parameters
    ----------
    grade : ImuGrade
        The IMU grade (its ``noise`` switch applies: zeros if False).

    Returns
    -------
    (12,) float64: 2σ²/τ per sensor, (rad/s)²/s (gyros) and (m/s²)²/s (accelerometers).
    """
    return 2.0 * grade.instability_si ** 2 / grade.correlation_s


__all__ = ["ImuGrade", "random_walk_variance_si"]
