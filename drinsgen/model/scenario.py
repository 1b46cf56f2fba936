"""The scenario: everything that defines the simulated data (not how fast it is computed).

A :class:`Scenario` gathers the ship's motion, the rotation scheme, the IMU grade, the
unmodelled error sources, the faults, the observation noise, the initial errors, the calibrated geometry between the two
systems and the time grid.  The truth and the navigation computer's nominal model are both
built from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from . import earth
from .attitude import axis_rotation
from .faults import FaultScenario
from .imu import ImuGrade
from .batched import matmul
from .observation import ObservationNoise
from .realism import ErrorSources
from .rotation import RotationScheme
from .trajectory import ShipMotion
from .units import ARCSEC


@dataclass(frozen=True)
class SimSettings:
    """The time grid and how it is computed (``sim`` in the config)."""

    #: the filter and observation step
    dt_s: float = 1.0
    #: midpoint-rule points for the step mean of C_s^n
    substeps: int = 4
    #: time simulated per chunk (memory ∝ batch × chunk)
    chunk_s: float = 300.0
    #: the depth-gauge damping loop of the vertical channel
    vertical_damping_period_s: float = 100.0
    #: IMU samples per second of the strapdown fidelity
    imu_rate_hz: float = 100.0


@dataclass(frozen=True)
class InitialErrors:
    """1-σ navigation errors at the start of navigation (after the fine alignment)."""

    level_arcsec: float = 5.0
    heading_arcsec: float = 60.0
    velocity_mps: float = 0.001
    position_m: float = 1.0
    height_m: float = 0.1

    def sigma_si(self, latitude_rad: float) -> np.ndarray:
        """1-σ of the nine navigation errors in SI.

        Parameters
        ----------
        latitude_rad : float
            Latitude (rad) at which the position σ (m) is turned into δL, δλ.

        Returns
        -------
        (9,) float64: σ of [φ_E, φ_N, φ_U, δv_E, δv_N, δv_U, δL, δλ, δh]
        (rad, m/s, rad, m).
        """
        r_m, r_n = earth.radii(torch.tensor(latitude_rad, dtype=torch.float64))
        lev, hdg = self.level_arcsec * ARCSEC, self.heading_arcsec * ARCSEC
        v = self.velocity_mps
        return np.array([lev, lev, hdg, v, v, v, self.position_m / float(r_m),
                         self.position_m / (float(r_n) * math.cos(latitude_rad)), self.height_m])


@dataclass(frozen=True)
class Scenario:
    """Everything that defines the simulated data (not how fast it is computed)."""

    duration_s: float = 72 * 3600.0
    dt_s: float = 1.0
    substeps: int = 4
    chunk_s: float = 300.0
    vertical_damping_period_s: float = 100.0
    motion: ShipMotion = field(default_factory=ShipMotion)
    rotation: RotationScheme = None
    offsets_s: tuple[float, float] = (0.0, 120.0)
    mounting_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: system 2's IMU centre relative to system 1's, body axes (m); only the strapdown
    #: fidelity sees it (the observation is lever-arm compensated, so the error model has none)
    lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    imu: ImuGrade = field(default_factory=ImuGrade)
    faults: FaultScenario = field(default_factory=FaultScenario)
    observation: ObservationNoise = field(default_factory=ObservationNoise)
    initial: InitialErrors = field(default_factory=InitialErrors)
    #: the error sources the filter's model leaves out (none by default: the paper's model)
    realism: ErrorSources = field(default_factory=ErrorSources)
    seed: int = 0
    fidelity: str = "error_state"  # or "strapdown" (drinsgen.truth.strapdown)
    imu_rate_hz: float = 100.0  # IMU sample rate of the strapdown fidelity

    @property
    def n_steps(self) -> int:
        """Number of filter steps in the run, ``round(duration_s / dt_s)``."""
        return int(round(self.duration_s / self.dt_s))

    @property
    def chunk_steps(self) -> int:
        """Filter steps per chunk, ``round(chunk_s / dt_s)`` (at least 1)."""
        return max(1, int(round(self.chunk_s / self.dt_s)))


def mounting_matrix(angles_deg) -> torch.Tensor:
    """C_{s20}^b: system 2's base frame relative to system 1's (roll, pitch, yaw about x, y, z).

    Parameters
    ----------
    angles_deg : sequence of 3 float
        Rotations about x, y and z (deg), applied as Rz(yaw) Ry(pitch) Rx(roll).

    Returns
    -------
    (3, 3) float64: C_{s20}^b.
    """
    r = [math.radians(a) for a in angles_deg]
    t = lambda a: torch.tensor(a, dtype=torch.float64)  # noqa: E731
    return matmul(matmul(axis_rotation(2, t(r[2])), axis_rotation(1, t(r[1]))), axis_rotation(0, t(r[0])))


def system_mounting(scenario: Scenario, system: int) -> torch.Tensor:
    """C_{s0}^b of system ``system`` (0 or 1): the identity for system 1, whose base defines
    b, and the calibrated mounting (:func:`mounting_matrix`) for system 2.

    Parameters
    ----------
    scenario : Scenario
        Its ``mounting_deg`` gives system 2's mounting.
    system : {0, 1}
        0 for system 1, 1 for system 2.

    Returns
    -------
    (3, 3) float64: C_{s0}^b.
    """
    return torch.eye(3, dtype=torch.float64) if system == 0 else mounting_matrix(scenario.mounting_deg)


__all__ = ["SimSettings", "InitialErrors", "Scenario", "system_mounting"]
