"""Ideal IMU samples along the true motion: what error-free sensors of each system output.

System k's IMU frame s_k is carried by the ship (C_b^n, from :class:`ShipMotion`), mounted
on the base with M_k and turned by its gimbals (C_s^b(t − offset_k), from
:class:`RotationScheme`)::

    C_s^n(t) = C_b^n(t) M_k C_s^b(t − offset_k)
    ω_is^s   = C_n^s (ω_ie^n + ω_en^n) + (M_k C_s^b)ᵀ ω_nb^b + ω_bs^s      (gyros)
    f^s      = C_n^s f^n                                                  (accelerometers)

The samples are increments over each IMU interval [t_j, t_j + dt], as an integrating IMU
delivers them: Δθ_j = ∫ ω_is^s dt and Δv_j = ∫ f^s dt in the (moving) sensor axes, by
3-point Gauss-Legendre quadrature, exact for motions that are polynomials of degree 5
over an interval (the sway has periods of seconds, the interval is 10 ms).  Gimbal flips
start and stop on whole seconds, so no rate discontinuity falls inside an interval at the
usual IMU rates.  Both IMUs sit at the ship's reference point (no lever arm yet).
"""

from __future__ import annotations

import numpy as np
import torch

from . import earth

_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(3)


def imu_to_nav(motion, rotation, offset_s: float, mounting: torch.Tensor, t_s: torch.Tensor,
               nav=None) -> torch.Tensor:
    """True C_s^n (…, 3, 3) of one system at times ``t_s``."""
    nav = motion.sample(t_s) if nav is None else nav
    return nav["C_bn"] @ mounting.to(t_s) @ rotation.imu_to_body(t_s - offset_s)


def rates_and_forces(motion, rotation, offset_s: float, mounting: torch.Tensor,
                     t_s: torch.Tensor):
    """(ω_is^s (T, 3) rad/s, f^s (T, 3) m/s²) of one system's ideal IMU at times ``t_s``."""
    nav = motion.sample(t_s)
    c_sb = mounting.to(t_s) @ rotation.imu_to_body(t_s - offset_s)
    c_ns = (nav["C_bn"] @ c_sb).transpose(-1, -2)
    w_in = earth.earth_rate_enu(nav["lat"]) + earth.transport_rate_enu(nav["lat"], nav["h"], nav["v"])
    w = (c_ns @ w_in.unsqueeze(-1) + c_sb.transpose(-1, -2) @ nav["w_nb_b"].unsqueeze(-1)).squeeze(-1)
    w = w + rotation.rate_in_imu(t_s - offset_s)
    f = (c_ns @ nav["f"].unsqueeze(-1)).squeeze(-1)
    return w, f


def increments(motion, rotation, offset_s: float, mounting: torch.Tensor, t0_s: float,
               n: int, dt_s: float):
    """Ideal (Δθ (n, 3) rad, Δv (n, 3) m/s) over [t0 + j dt, t0 + (j+1) dt], j = 0 … n−1."""
    starts = t0_s + dt_s * torch.arange(n, dtype=torch.float64)
    nodes = torch.from_numpy(0.5 * (_NODES + 1.0))
    t = (starts.unsqueeze(1) + dt_s * nodes.unsqueeze(0)).reshape(-1)
    w, f = rates_and_forces(motion, rotation, offset_s, mounting, t)
    weights = torch.from_numpy(0.5 * _WEIGHTS).view(1, 3, 1) * dt_s
    return (w.view(n, 3, 3) * weights).sum(1), (f.view(n, 3, 3) * weights).sum(1)
