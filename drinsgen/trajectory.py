"""Nominal ship motion: what the error model needs along the trajectory.

Two motions, both shared by every trajectory of a shard (the per-trajectory part of a
scenario is the IMU errors and faults, not the ship's path):

* ``moored``: static at a site (default the paper's turntable site 28.222° N, 112.993° E).
* ``cruise``: constant speed over ground and mean heading (a rhumb line), with sinusoidal
  roll, pitch and yaw sway from sea waves.  Sway is a rotation about the IMU centre, so it
  changes C_b^n but not the specific force; heave and surge are not modelled here.

For an ENU frame the specific force of a vehicle at constant velocity is
``f^n = (2 ω_ie^n + ω_en^n) × v^n - g^n`` with ``g^n = [0, 0, -g]`` (Titterton & Weston eq. 3.69).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from . import earth
from .rotation_math import axis_rotation, body_to_nav, skew


@dataclass(frozen=True)
class ShipMotion:
    kind: str = "moored"
    latitude_deg: float = 28.222
    longitude_deg: float = 112.993
    height_m: float = 0.0
    heading_deg: float = 0.0
    speed_mps: float = 0.0
    roll_amplitude_deg: float = 0.0
    roll_period_s: float = 10.0
    pitch_amplitude_deg: float = 0.0
    pitch_period_s: float = 8.0
    yaw_amplitude_deg: float = 0.0
    yaw_period_s: float = 12.0

    def validate(self, duration_s: float) -> None:
        if self.kind not in ("moored", "cruise"):
            raise ValueError(f"trajectory.kind: {self.kind!r}; allowed: moored, cruise")
        if not -80.0 <= self.latitude_deg <= 80.0:
            raise ValueError(
                f"trajectory.latitude_deg: {self.latitude_deg}; allowed: -80 to 80 "
                "(the ENU error model is singular at the poles)")
        if self.speed_mps < 0:
            raise ValueError(f"trajectory.speed_mps: must be >= 0, got {self.speed_mps}")
        for name in ("roll_period_s", "pitch_period_s", "yaw_period_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"trajectory.{name}: must be > 0, got {getattr(self, name)}")
        if self.kind == "cruise":
            r_m, _ = earth.radii(torch.tensor(math.radians(self.latitude_deg)))
            dlat = math.degrees(self.speed_mps * math.cos(math.radians(self.heading_deg))
                                * duration_s / float(r_m))
            if abs(self.latitude_deg + dlat) > 80.0:
                raise ValueError(
                    "trajectory: the cruise leaves the latitude band -80..80 deg within "
                    f"duration ({self.latitude_deg:+.1f} → {self.latitude_deg + dlat:+.1f} deg); "
                    "lower trajectory.speed_mps or change trajectory.heading_deg")

    # ---------------------------------------------------------------- sampling
    def sample(self, t_s: torch.Tensor) -> dict[str, torch.Tensor]:
        """Navigation quantities at times ``t_s`` (shape (T,), float64).

        Returns a dict of tensors: ``lat``, ``lon`` (rad, (T,)), ``h`` (m, (T,)),
        ``v`` (m/s ENU, (T, 3)), ``f`` (specific force ENU m/s², (T, 3)),
        ``C_bn`` (body to nav, (T, 3, 3)) and ``w_nb_b`` (body rate w.r.t. n in b, (T, 3)).
        """
        dt, dev = t_s.dtype, t_s.device
        lat0 = torch.tensor(math.radians(self.latitude_deg), dtype=dt, device=dev)
        lon0 = math.radians(self.longitude_deg)
        psi = math.radians(self.heading_deg)
        moving = self.kind == "cruise"
        speed = self.speed_mps if moving else 0.0
        ve, vn = speed * math.sin(psi), speed * math.cos(psi)
        r_m0, _ = earth.radii(lat0, self.height_m)
        lat = lat0 + vn * t_s / r_m0
        _, r_n_mid = earth.radii(0.5 * (lat0 + lat), self.height_m)
        lon = lon0 + ve * t_s / (r_n_mid * torch.cos(0.5 * (lat0 + lat)))
        h = torch.full_like(t_s, self.height_m)
        v = torch.stack([torch.full_like(t_s, ve), torch.full_like(t_s, vn), torch.zeros_like(t_s)], -1)
        g = earth.gravity(lat, h)
        w_ie = earth.earth_rate_enu(lat)
        w_en = earth.transport_rate_enu(lat, h, v)
        f = (skew(2 * w_ie + w_en) @ v.unsqueeze(-1)).squeeze(-1)
        f = f + torch.stack([torch.zeros_like(g), torch.zeros_like(g), g], -1)

        def sway(amp_deg, period_s, phase):
            if not moving or amp_deg == 0.0:
                return torch.zeros_like(t_s), torch.zeros_like(t_s)
            w = 2 * math.pi / period_s
            a = math.radians(amp_deg)
            return a * torch.sin(w * t_s + phase), a * w * torch.cos(w * t_s + phase)

        roll, droll = sway(self.roll_amplitude_deg, self.roll_period_s, 0.0)
        pitch, dpitch = sway(self.pitch_amplitude_deg, self.pitch_period_s, 1.0)
        yaw, dyaw = sway(self.yaw_amplitude_deg, self.yaw_period_s, 2.0)
        c_bn = body_to_nav(roll, pitch, psi + yaw)
        # exact Euler kinematics for C = Rz(-ψ) Rx(θ) Ry(γ):
        # w_nb^b = Ry(γ)ᵀ [θ̇, 0, 0] + [0, γ̇, 0] + C_n^b [0, 0, -ψ̇]
        ry_t = axis_rotation(1, roll).transpose(-1, -2)
        e_x = torch.stack([dpitch, torch.zeros_like(t_s), torch.zeros_like(t_s)], -1)
        e_y = torch.stack([torch.zeros_like(t_s), droll, torch.zeros_like(t_s)], -1)
        e_z = torch.stack([torch.zeros_like(t_s), torch.zeros_like(t_s), -dyaw], -1)
        w_nb_b = ((ry_t @ e_x.unsqueeze(-1)).squeeze(-1) + e_y
                  + (c_bn.transpose(-1, -2) @ e_z.unsqueeze(-1)).squeeze(-1))
        return {"lat": lat, "lon": lon, "h": h, "v": v, "f": f, "C_bn": c_bn, "w_nb_b": w_nb_b}
