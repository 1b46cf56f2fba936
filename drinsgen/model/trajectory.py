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
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import torch

from . import earth
from .attitude import axis_rotation, body_to_nav, skew
from .batched import matvec
from .limits import require_positive

#: samples per thread in a block of :meth:`ShipMotion.sample` (a block's temporaries, 16
#: Gauss-Legendre nodes per sample in the rhumb line, then fit each core's level-2 cache)
SAMPLES_PER_THREAD = 16384


def sample_blocks(n: int) -> list[slice]:
    """The blocks in which a grid of ``n`` sample times is evaluated: SAMPLES_PER_THREAD per
    PyTorch thread each (the threads share a block's elementwise operations)."""
    size = SAMPLES_PER_THREAD * max(1, torch.get_num_threads())
    return [slice(i, i + size) for i in range(0, n, size)]


def _in_blocks(block, t_s: torch.Tensor) -> dict[str, torch.Tensor]:
    """``block(t_s)`` evaluated over :func:`sample_blocks` and joined: every quantity is a
    function of its own sample time alone, so the blocks give the bits of one pass, and a
    block's temporaries stay in the cores' caches, where a whole chunk's did not."""
    blocks = sample_blocks(t_s.shape[0])
    if len(blocks) == 1:
        return block(t_s)
    parts = [block(t_s[b]) for b in blocks]
    return {k: torch.cat([p[k] for p in parts]) for k in parts[0]}

#: results of :meth:`ShipMotion.sample` kept for a repeat of the same times (a chunk asks
#: for at most three sets of times before the next chunk's)
RECENT_SAMPLES = 4
#: the most times a kept result may have (a chunk's step-mean grid has chunk_s·substeps/dt)
RECENT_MAX_TIMES = 1 << 16
_RECENT: OrderedDict = OrderedDict()
_RECENT_LOCK = threading.Lock()  # threads of one process may sample at once

_GL_NODES, _GL_WEIGHTS = (torch.from_numpy(a) for a in np.polynomial.legendre.leggauss(16))


def _integral(fun, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """∫_a^b fun(x) dx elementwise by 16-point Gauss-Legendre (exact to rounding for the
    smooth integrands here over spans of a few degrees)."""
    nodes = _GL_NODES.to(a.dtype).to(a.device)
    weights = _GL_WEIGHTS.to(a.dtype).to(a.device)
    half, mid = 0.5 * (b - a), 0.5 * (b + a)
    x = mid.unsqueeze(-1) + half.unsqueeze(-1) * nodes
    return half * (fun(x) * weights).sum(-1)


def rhumb_line(lat0: torch.Tensor, lon0: float, h: float, ve: float, vn: float,
               t_s: torch.Tensor):
    """Latitude and longitude (rad) at times ``t_s`` of a constant-velocity course v^n =
    [ve, vn, 0] on the WGS-84 ellipsoid at height h, solving the navigation equations
    L̇ = v_N/(R_M + h), λ̇ = v_E/((R_N + h) cos L) exactly: L from the meridian arc
    ∫(R_M + h) dL = v_N t (Newton), λ from dλ/dL = (R_M + h)/((R_N + h) cos L)·v_E/v_N.
    A truth that satisfies its own navigation equations is what lets a strapdown solution
    reproduce it.

    Parameters
    ----------
    lat0 : () float64 tensor or float
        Latitude at t = 0 (rad).
    lon0 : float
        Longitude at t = 0 (rad).
    h : float
        Constant height above the ellipsoid (m).
    ve, vn : float
        Constant east and north velocity (m/s).
    t_s : (…) float
        Times since the start of navigation (s); computed in float64.

    Returns
    -------
    lat, lon : (…) in ``t_s.dtype``
        Latitude L and longitude λ (rad).
    """
    t = t_s.to(torch.float64)
    lat0 = torch.as_tensor(lat0, dtype=torch.float64, device=t.device)
    r_m0, r_n0 = earth.radii(lat0, h)
    if vn == 0.0:
        lat = lat0 + torch.zeros_like(t)
        lon = lon0 + ve * t / (r_n0 * torch.cos(lat0))
        return lat.to(t_s.dtype), lon.to(t_s.dtype)
    r_meridian = lambda x: earth.radii(x, h)[0]  # noqa: E731
    lat = lat0 + vn * t / r_m0
    for _ in range(4):  # Newton on ∫_{L0}^{L} (R_M + h) dL − v_N t = 0
        arc = _integral(r_meridian, lat0.expand_as(lat), lat)
        lat = lat - (arc - vn * t) / r_meridian(lat)

    def dlon_dlat(x):
        r_mh, r_nh = earth.radii(x, h)
        return r_mh / (r_nh * torch.cos(x))

    lon = lon0 + (ve / vn) * _integral(dlon_dlat, lat0.expand_as(lat), lat)
    return lat.to(t_s.dtype), lon.to(t_s.dtype)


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
        """Check the fields; ``ValueError`` names the offending ``trajectory.*`` field.

        Parameters
        ----------
        duration_s : float
            Length of the run (s): a cruise must stay within latitudes ±80° over it.
        """
        # kind is a choice: the schema's enum checks it
        if not -80.0 <= self.latitude_deg <= 80.0:
            raise ValueError(
                f"trajectory.latitude_deg: {self.latitude_deg}; allowed: -80 to 80 "
                "(the ENU error model is singular at the poles)")
        require_positive("trajectory.speed_mps", self.speed_mps, or_zero=True)
        for name in ("roll_period_s", "pitch_period_s", "yaw_period_s"):
            require_positive(f"trajectory.{name}", getattr(self, name))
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
        """Navigation quantities at times ``t_s``.

        Parameters
        ----------
        t_s : (T,) float64
            Times since the start of navigation (s).

        Returns
        -------
        dict of tensors, in ``t_s.dtype``:
            ``lat``, ``lon`` : (T,) latitude and longitude (rad);
            ``h`` : (T,) height (m);
            ``v`` : (T, 3) velocity, ENU (m/s);
            ``f`` : (T, 3) specific force f^n = (2 ω_ie^n + ω_en^n) × v^n − g^n, ENU (m/s²);
            ``c_bn`` : (T, 3, 3) C_b^n, body to nav;
            ``w_nb_b`` : (T, 3) ω_nb^b, body rate w.r.t. n in body axes (rad/s).
            A new dict of new tensors (copies of a kept result at a repeat).
        """
        if t_s.device.type != "cpu" or t_s.numel() > RECENT_MAX_TIMES or RECENT_SAMPLES < 1:
            return self._sample(t_s)
        # a pure function of the times, asked for the same times up to three times a chunk
        # (the nominal model's step means, then the unmodelled sources' sensor inputs of each
        # system): the last few results are kept, found by the times' bytes, so a repeat is
        # copies of the kept tensors (bit for bit, by construction), not the arithmetic again
        key = (self, t_s.dtype, tuple(t_s.shape), t_s.contiguous().numpy().tobytes())
        with _RECENT_LOCK:
            found = _RECENT.get(key)
            if found is not None:
                _RECENT.move_to_end(key)
        if found is None:
            found = self._sample(t_s)
            with _RECENT_LOCK:
                _RECENT[key] = found
                while len(_RECENT) > RECENT_SAMPLES:
                    _RECENT.popitem(last=False)
        # copies: a caller writing into its tensors cannot change a later chunk's (a copy
        # costs a few per cent of the computation it saves)
        return {k: v.clone() for k, v in found.items()}

    def navigation(self, t_s: torch.Tensor) -> dict[str, torch.Tensor]:
        """The navigation state alone at times ``t_s``: :meth:`sample`'s ``lat``, ``lon``,
        ``h``, ``v`` and ``f``, the same bits, without the attitude (what the error model's
        A needs, :func:`drinsgen.model.error_model.navigation_matrix`).

        Parameters
        ----------
        t_s : (T,) float64
            Times since the start of navigation (s).

        Returns
        -------
        dict of tensors, in ``t_s.dtype``: ``lat``, ``lon`` (T,) rad, ``h`` (T,) m, ``v`` (T, 3)
        m/s ENU, ``f`` (T, 3) m/s² ENU, as :meth:`sample`; new tensors.
        """
        return _in_blocks(self._navigation, t_s)

    def _navigation(self, t_s: torch.Tensor) -> dict[str, torch.Tensor]:
        """Position, velocity and specific force at ``t_s``: one block of :meth:`navigation`
        and the first part of one of :meth:`_sample`'s."""
        dt, dev = t_s.dtype, t_s.device
        lat0 = torch.tensor(math.radians(self.latitude_deg), dtype=dt, device=dev)
        lon0 = math.radians(self.longitude_deg)
        psi = math.radians(self.heading_deg)
        speed = self.speed_mps if self.kind == "cruise" else 0.0
        ve, vn = speed * math.sin(psi), speed * math.cos(psi)
        lat, lon = rhumb_line(lat0, lon0, self.height_m, ve, vn, t_s)
        h = torch.full_like(t_s, self.height_m)
        v = torch.stack([torch.full_like(t_s, ve), torch.full_like(t_s, vn), torch.zeros_like(t_s)], -1)
        g = earth.gravity(lat, h)
        w_ie = earth.earth_rate_enu(lat)
        w_en = earth.transport_rate_enu(lat, h, v)
        f = matvec(skew(2 * w_ie + w_en), v)
        f = f + torch.stack([torch.zeros_like(g), torch.zeros_like(g), g], -1)
        return {"lat": lat, "lon": lon, "h": h, "v": v, "f": f}

    def _sample(self, t_s: torch.Tensor) -> dict[str, torch.Tensor]:
        """:meth:`sample` computed (no look-up of recent results), in blocks."""
        return _in_blocks(self._sample_block, t_s)

    def _sample_block(self, t_s: torch.Tensor) -> dict[str, torch.Tensor]:
        """:meth:`sample` of one block of times."""
        nav = self._navigation(t_s)
        psi = math.radians(self.heading_deg)
        moving = self.kind == "cruise"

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
        w_nb_b = matvec(ry_t, e_x) + e_y + matvec(c_bn.transpose(-1, -2), e_z)
        return {**nav, "c_bn": c_bn, "w_nb_b": w_nb_b}


__all__ = ["SAMPLES_PER_THREAD", "sample_blocks", "ShipMotion"]
