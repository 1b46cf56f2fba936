"""Navigation errors of a full strapdown solution along the scenario's true motion.

This is the reference the error-state simulation is validated against: the ideal IMU
samples of one system (:mod:`drinsgen.imu_samples`) get the given sensor errors and drive
the nonlinear mechanisation (:mod:`drinsgen.strapdown`); the navigation errors are the
solution minus the truth, in the error model's conventions (φ with C' = (I − φ×) C; δv;
δL, δλ, δh), at every filter step.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .imu_samples import imu_to_nav, increments
from .rotation_math import skew
from .simulator import Scenario, mounting_matrix
from .strapdown import StrapdownSystem, attitude_error


def truth_navigation(scenario: Scenario, system: int, t_s: torch.Tensor):
    """(C_s^n (T, 3, 3), v (T, 3), [L, λ, h] (T, 3)) of system ``system`` (0 or 1)."""
    sc = scenario
    mount = torch.eye(3, dtype=torch.float64) if system == 0 else mounting_matrix(sc.mounting_deg)
    nav = sc.motion.sample(t_s)
    c_sn = imu_to_nav(sc.motion, sc.rotation, sc.offsets_s[system], mount, t_s, nav)
    return c_sn, nav["v"], torch.stack([nav["lat"], nav["lon"], nav["h"]], -1)


def strapdown_navigation_errors(scenario: Scenario, system: int, bias_si: torch.Tensor,
                                initial_errors: torch.Tensor | None = None,
                                imu_rate_hz: float = 100.0, chunk_s: float = 3600.0):
    """Navigation errors (B, T, 9) at t_k = k·dt_s, k = 1 … T, of B strapdown solutions.

    bias_si (B, 6): constant gyro drift (rad/s) and accelerometer bias (m/s²) in IMU axes;
    initial_errors (B, 9): φ, δv, δL δλ δh at t = 0 (default zero).
    """
    sc = scenario
    B = bias_si.shape[0]
    dt = 1.0 / imu_rate_hz
    per_step = int(round(sc.dt_s / dt))
    if abs(per_step * dt - sc.dt_s) > 1e-9 * sc.dt_s or per_step % 2:
        raise ValueError(f"imu_rate_hz: {imu_rate_hz} must give an even number of samples "
                         f"per filter step ({sc.dt_s} s)")
    mount = torch.eye(3, dtype=torch.float64) if system == 0 else mounting_matrix(sc.mounting_deg)
    offset = sc.offsets_s[system]
    e0 = torch.zeros(B, 9, dtype=torch.float64) if initial_errors is None else \
        torch.as_tensor(initial_errors, dtype=torch.float64)
    c0, v0, p0 = truth_navigation(sc, system, torch.zeros(1, dtype=torch.float64))
    c_start = torch.linalg.matrix_exp(skew(-e0[:, :3])) @ c0
    sd = StrapdownSystem(B, dt, sc.motion.height_m, sc.vertical_damping_period_s)
    sd.start(c_start, v0 + e0[:, 3:6], p0 + e0[:, 6:9])
    n_total = sc.n_steps
    steps_chunk = max(1, int(round(chunk_s / sc.dt_s)))
    out = []
    for k0 in range(0, n_total, steps_chunk):
        n_out = min(steps_chunk, n_total - k0)
        t0 = k0 * sc.dt_s
        dth, dv = increments(sc.motion, sc.rotation, offset, mount, t0, n_out * per_step, dt)
        bias = np.broadcast_to(torch.as_tensor(bias_si, dtype=torch.float64).numpy()[:, None, :],
                               (B, n_out, 6))
        c, v, p = sd.run(dth.numpy(), dv.numpy(), bias, per_step)
        t_out = t0 + sc.dt_s * torch.arange(1, n_out + 1, dtype=torch.float64)
        ct, vt, pt = truth_navigation(sc, system, t_out)
        phi = attitude_error(c, ct.unsqueeze(0))
        out.append(torch.cat([phi, v - vt, p - pt], -1))
    return torch.cat(out, 1)


def error_state_navigation_errors(scenario: Scenario, system: int, bias_si: torch.Tensor,
                                  initial_errors: torch.Tensor | None = None):
    """The same errors (B, T, 9) from the linear error model of :mod:`drinsgen.error_model`
    (the transition matrices of :class:`drinsgen.simulator.NominalModel`), no noise."""
    from .simulator import NominalModel
    B = bias_si.shape[0]
    x = torch.zeros(B, 30, dtype=torch.float64)
    base = 15 * system
    x[:, base + 9:base + 15] = torch.as_tensor(bias_si, dtype=torch.float64)
    if initial_errors is not None:
        x[:, base:base + 9] = torch.as_tensor(initial_errors, dtype=torch.float64)
    out = []
    for chunk in NominalModel(scenario).chunks():
        seq = torch.empty(B, chunk.phi.shape[0], 9, dtype=torch.float64)
        for j in range(chunk.phi.shape[0]):
            x = x @ chunk.phi[j].T
            seq[:, j] = x[:, base:base + 9]
        out.append(seq)
    return torch.cat(out, 1)


def horizontal_position_m(errors: torch.Tensor, lat_rad: float) -> torch.Tensor:
    """|δp_horizontal| (…,) in m from δL, δλ (errors (…, 9))."""
    r = 6.371e6
    return torch.sqrt((errors[..., 6] * r) ** 2 + (errors[..., 7] * r * math.cos(lat_rad)) ** 2)
