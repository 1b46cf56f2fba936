"""Indexed rotation of the IMU in a dual-axis gimbal: C_s^b(t) and the encoder angles.

Mechanism (documented convention):

* The **outer** axis (``x`` by default) is fixed in the base, i.e. in the body frame b.
* The **inner** axis (``z`` by default) is fixed in the outer gimbal and therefore in the IMU.
* ``C_s^b = R_outer(α) · R_inner(β)`` with α, β the outer and inner encoder angles;
  at zero angles the IMU frame s coincides with b (system 1's frame s10 of the paper).

A scheme is a table of positions; position ``i`` is a flip of the axis ``axis_i`` by
``angle_i`` at ``rate`` followed by a stop of ``stop_s``.  The classical 16-position scheme
(as in PSINS' ``test_RSINS_2_axis.m``) flips 180° at 10 °/s (18 s) and stops 60 s:
78 s per position, 1248 s per cycle, and returns the IMU to its start orientation.
System k runs the same table delayed by its start offset; before it starts it rests at
zero angles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .attitude import axis_rotation
from .batched import matmul, matvec
from .limits import require_positive

_AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class RotationSettings:
    """The rotation table as configured (:meth:`RotationScheme.from_table`'s arguments)."""

    name: str = "custom"
    sequence: tuple = ()  # "Z+" / "X-" entries, or {axis, angle_deg}
    rate_dps: float = 10.0
    stop_s: float = 60.0
    angle_deg: float = 180.0
    outer_axis: str = "x"
    inner_axis: str = "z"
    offset_s: float = 120.0  # system 2's start after system 1's


@dataclass(frozen=True)
class RotationScheme:
    """A rotation table. ``flips`` holds ``(axis, angle_rad)``; axis 0/1/2 = x/y/z."""

    name: str
    flips: tuple[tuple[int, float], ...]
    rate_radps: float
    stop_s: float
    outer_axis: int = 0
    inner_axis: int = 2

    @classmethod
    def from_table(cls, name, sequence, rate_dps, stop_s, angle_deg=180.0,
                   outer_axis="x", inner_axis="z") -> "RotationScheme":
        """Build from entries like ``"Z+"``/``"X-"`` (``angle_deg`` each) or
        ``{"axis": "z", "angle_deg": -90}``.

        Parameters
        ----------
        name : str
            The scheme's name.
        sequence : sequence of str or dict
            The positions in order: ``"Z+"``-style flips of ``±angle_deg`` or dicts with
            ``axis`` (x, y or z) and ``angle_deg``; every axis must be a gimbal axis.
        rate_dps : float
            Flip rate (deg/s), > 0 when there are flips.
        stop_s : float
            Stop after each flip (s), >= 0.
        angle_deg : float, default 180
            The flip angle of a ``"Z+"``-style entry (deg).
        outer_axis, inner_axis : {"x", "y", "z"}, default "x", "z"
            The gimbal axes (two different ones).

        Returns
        -------
        RotationScheme: angles in rad, rate in rad/s, axes as 0/1/2.

        Raises ``ValueError`` naming the offending ``rotation.*`` field.
        """
        if outer_axis not in _AXES or inner_axis not in _AXES or outer_axis == inner_axis:
            raise ValueError(
                f"rotation.outer_axis/inner_axis: got {outer_axis!r}/{inner_axis!r}; "
                "allowed: two different axes among x, y, z")
        flips = []
        for k, entry in enumerate(sequence):
            if isinstance(entry, str):
                s = entry.strip().lower()
                if len(s) != 2 or s[0] not in _AXES or s[1] not in "+-":
                    raise ValueError(
                        f"rotation.sequence[{k}]: {entry!r} is not a flip; allowed: "
                        "an axis letter and a sign, e.g. 'Z+', 'X-'")
                axis_name, angle = s[0], (angle_deg if s[1] == "+" else -angle_deg)
            else:
                axis_name, angle = str(entry["axis"]).lower(), float(entry["angle_deg"])
            if axis_name not in (outer_axis, inner_axis):
                raise ValueError(
                    f"rotation.sequence[{k}]: axis {axis_name!r} is not a gimbal axis; "
                    f"allowed: {outer_axis} (outer), {inner_axis} (inner)")
            flips.append((_AXES[axis_name], math.radians(angle)))
        if flips:
            require_positive("rotation.rate_dps", rate_dps)
        require_positive("rotation.stop_s", stop_s, or_zero=True)
        return cls(name, tuple(flips), math.radians(rate_dps), float(stop_s),
                   _AXES[outer_axis], _AXES[inner_axis])

    # ------------------------------------------------------------------ timing
    @property
    def position_durations_s(self) -> list[float]:
        """Duration of each position (s): |angle| / rate + ``stop_s``, one per flip."""
        return [abs(a) / self.rate_radps + self.stop_s for _, a in self.flips]

    @property
    def cycle_s(self) -> float:
        """Length of one pass through the table (``inf`` for a scheme with no flips)."""
        return sum(self.position_durations_s) if self.flips else math.inf

    def breakpoints_s(self) -> list[float]:
        """Start and end times of every flip within one cycle (for step alignment)."""
        out, t = [], 0.0
        for (_, a), d in zip(self.flips, self.position_durations_s):
            out += [t, t + abs(a) / self.rate_radps]
            t += d
        return out

    # ------------------------------------------------------------------ angles
    def _locate(self, t_s: torch.Tensor):
        """Where times ``t_s`` fall in the table: (completed cycles, index of the position,
        time since that position's flip began, per-position angles (rad) and outer flags)."""
        dev, dt = t_s.device, t_s.dtype
        dur = torch.tensor(self.position_durations_s, dtype=dt, device=dev)
        starts = torch.cumsum(dur, 0) - dur
        axis = torch.tensor([a for a, _ in self.flips], device=dev)
        ang = torch.tensor([a for _, a in self.flips], dtype=dt, device=dev)
        is_outer = (axis == self.outer_axis).to(dt)
        tt = t_s.clamp(min=0.0)
        n_cycles = torch.floor(tt / self.cycle_s)
        tc = tt - n_cycles * self.cycle_s
        idx = (torch.searchsorted(starts, tc.reshape(-1), right=True) - 1).clamp(0, len(dur) - 1)
        idx = idx.reshape(tc.shape)
        return n_cycles, idx, tc - starts[idx], ang, is_outer

    def encoder_angles(self, t_s: torch.Tensor):
        """Outer and inner gimbal angles α, β (rad) at times ``t_s``.

        Negative times (before the system starts) give zero angles.

        Parameters
        ----------
        t_s : (…) float64
            Times since this system's start (s), any shape.

        Returns
        -------
        alpha, beta : (…) float64
            The outer and inner encoder angles (rad), accumulated over completed cycles.
        """
        if not self.flips:
            z = torch.zeros_like(t_s)
            return z, z
        n_cycles, idx, tau, ang, is_outer = self._locate(t_s)
        outer_step, inner_step = ang * is_outer, ang * (1.0 - is_outer)
        outer_before = torch.cumsum(outer_step, 0) - outer_step
        inner_before = torch.cumsum(inner_step, 0) - inner_step
        progress = torch.minimum(tau * self.rate_radps, ang[idx].abs()) * torch.sign(ang[idx])
        outer = n_cycles * outer_step.sum() + outer_before[idx] + progress * is_outer[idx]
        inner = n_cycles * inner_step.sum() + inner_before[idx] + progress * (1 - is_outer[idx])
        started = (t_s >= 0).to(t_s.dtype)
        return outer * started, inner * started

    def encoder_rates(self, t_s: torch.Tensor):
        """Outer and inner gimbal rates α̇, β̇ (rad/s) at times ``t_s``: ±rate during a flip,
        0 during a stop and before the start (one-sided at a breakpoint: the rate of the
        segment that starts there).

        Parameters
        ----------
        t_s : (…) float64
            Times since this system's start (s), any shape.

        Returns
        -------
        alpha_dot, beta_dot : (…) float64
            The outer and inner encoder rates (rad/s).
        """
        if not self.flips:
            z = torch.zeros_like(t_s)
            return z, z
        _, idx, tau, ang, is_outer = self._locate(t_s)
        moving = (tau * self.rate_radps < ang[idx].abs()).to(t_s.dtype) * (t_s >= 0).to(t_s.dtype)
        rate = moving * torch.sign(ang[idx]) * self.rate_radps
        return rate * is_outer[idx], rate * (1.0 - is_outer[idx])

    def rate_in_imu(self, t_s: torch.Tensor) -> torch.Tensor:
        """ω_bs^s: the IMU's angular rate relative to the base, in IMU axes.
        With C_s^b = R_o(α) R_i(β): ω_bs^s = α̇ R_i(β)ᵀ e_o + β̇ e_i.

        Parameters
        ----------
        t_s : (…) float64
            Times since this system's start (s), any shape.

        Returns
        -------
        (…, 3) float64: ω_bs^s (rad/s).
        """
        outer, inner = self.encoder_angles(t_s)
        d_outer, d_inner = self.encoder_rates(t_s)
        e_o = torch.zeros(t_s.shape + (3,), dtype=t_s.dtype, device=t_s.device)
        e_o[..., self.outer_axis] = d_outer
        w = matvec(axis_rotation(self.inner_axis, inner).transpose(-1, -2), e_o)
        w[..., self.inner_axis] += d_inner
        return w

    def imu_to_body(self, t_s: torch.Tensor) -> torch.Tensor:
        """C_s^b(t) = R_outer(α) R_inner(β).

        Parameters
        ----------
        t_s : (…) float64
            Times since this system's start (s), any shape.

        Returns
        -------
        (…, 3, 3) float64: C_s^b, IMU frame to base (body) frame.
        """
        outer, inner = self.encoder_angles(t_s)
        return matmul(axis_rotation(self.outer_axis, outer), axis_rotation(self.inner_axis, inner))


__all__ = ["RotationSettings", "RotationScheme"]
