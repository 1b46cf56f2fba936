"""The geometric-constraint observation between the two systems (paper eq. 9).

With the encoder angles and the calibrated mounting matrix removed, the difference of the
two attitude outputs is φ_1 - φ_2; the lever-arm-compensated horizontal velocity and
position differences give δv_E1 - δv_E2, δv_N1 - δv_N2, δL_1 - δL_2, δλ_1 - δλ_2; a depth
gauge observes each height error.  Our 9 rows (the vertical velocity difference is left
out: with the depth-gauge damping both vertical channels are bounded and δv_U carries no
information on the biases that δh does not)::

    z = [φ_E1-φ_E2, φ_N1-φ_N2, φ_U1-φ_U2, δv_E1-δv_E2, δv_N1-δv_N2,
         δL_1-δL_2, δλ_1-δλ_2, δh_1, δh_2]

``H`` is therefore a ±1 selection: :data:`PLUS` and :data:`MINUS` give the joint-state
index entering each row with + and - (``-1``: none).  The measurement noise R is diagonal.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from . import earth
from .attitude import attitude_error
from .limits import require_positive
from .units import ARCSEC

COMPONENTS = ("dphi_E", "dphi_N", "dphi_U", "ddv_E", "ddv_N", "ddL", "ddlon", "dh1", "dh2")
UNITS = ("rad", "rad", "rad", "m/s", "m/s", "rad", "rad", "m", "m")
PLUS = (0, 1, 2, 3, 4, 6, 7, 8, 23)
MINUS = (15, 16, 17, 18, 19, 21, 22, -1, -1)
#: :data:`MINUS` with 30 for "none": the index of a zero appended to the joint state
MINUS_OR_ZERO = tuple(m if m >= 0 else 30 for m in MINUS)
N_OBS = 9


def observe(x: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    """z = H x + v (eq. 9) for the error-state truth.

    Parameters
    ----------
    x : (…, 30) the true joint error state, SI
    noise : (…, 9) the observation noise v, SI

    Returns z (…, 9), SI."""
    padded = torch.nn.functional.pad(x, (0, 1))
    plus = torch.tensor(PLUS, device=x.device)
    minus = torch.tensor(MINUS_OR_ZERO, device=x.device)
    return padded[..., plus] - padded[..., minus] + noise


def observe_solutions(c_bn, velocity, position, gauge_height_m, noise: torch.Tensor) -> torch.Tensor:
    """z from the two systems' own navigation outputs, as the navigation computer forms it
    (the strapdown truth): the attitude difference of the ship's attitude from each system,
    the horizontal velocity and position differences, and each system's height against the
    depth gauge, with system 2's outputs already brought to system 1's location.

    Parameters
    ----------
    c_bn : two (…, 3, 3) C_b^n, one per system
    velocity, position : two (…, 3) each: [v_E, v_N, v_U] m/s, [L, λ (rad), h (m)]
    gauge_height_m : the depth gauge's height at the reference point (m)
    noise : (…, 9) the observation noise v, SI

    Returns z (…, 9), SI, in the order of :data:`COMPONENTS`."""
    return torch.cat([attitude_error(c_bn[0], c_bn[1]),
                      velocity[0][..., :2] - velocity[1][..., :2],
                      position[0][..., :2] - position[1][..., :2],
                      position[0][..., 2:] - gauge_height_m,
                      position[1][..., 2:] - gauge_height_m], -1) + noise


def selection_matrix(dtype=torch.float64, device=None) -> torch.Tensor:
    """H (9, 30) as a dense ±1 matrix (the reference implementation uses it as is).

    Parameters
    ----------
    dtype : torch.dtype, default float64
    device : torch.device or str, optional

    Returns
    -------
    (9, 30) ``dtype``: H with z = H x (eq. 9), rows in the order of :data:`COMPONENTS`.
    """
    h = torch.zeros(N_OBS, 30, dtype=dtype, device=device)
    for row, (p, m) in enumerate(zip(PLUS, MINUS)):
        h[row, p] = 1.0
        if m >= 0:
            h[row, m] = -1.0
    return h


@dataclass(frozen=True)
class ObservationNoise:
    """1-σ noise of each observation component, user units (R = diag(σ²) in SI,
    :meth:`sigma_si`)."""

    #: the attitude difference, after the encoder angles and the mounting are removed
    attitude_arcsec: float = 2.0
    #: the lever-arm-compensated horizontal velocity difference
    velocity_mps: float = 0.005
    #: the horizontal position difference
    position_m: float = 0.5
    #: each system's height against its depth gauge
    height_m: float = 0.1

    def validate(self):
        """Check the fields; ``ValueError`` names the offending ``observation.*`` field."""
        for f in ("attitude_arcsec", "velocity_mps", "position_m", "height_m"):
            require_positive(f"observation.{f}", getattr(self, f))

    def sigma_si(self, latitude_rad: float) -> torch.Tensor:
        """σ of each component in SI: the square root of R's diagonal.

        Parameters
        ----------
        latitude_rad : float
            Latitude (rad) at which the horizontal position σ (m) is turned into δL, δλ.

        Returns
        -------
        (9,) float64: σ in the order of :data:`COMPONENTS` (rad, m/s, rad, m).
        """
        lat = torch.tensor(latitude_rad, dtype=torch.float64)
        r_m, r_n = earth.radii(lat)
        a = self.attitude_arcsec * ARCSEC
        return torch.tensor([a, a, a, self.velocity_mps, self.velocity_mps,
                             self.position_m / float(r_m),
                             self.position_m / (float(r_n) * float(torch.cos(lat))),
                             self.height_m, self.height_m], dtype=torch.float64)


__all__ = ["COMPONENTS", "UNITS", "PLUS", "MINUS", "MINUS_OR_ZERO", "N_OBS", "observe",
           "observe_solutions", "selection_matrix", "ObservationNoise"]
