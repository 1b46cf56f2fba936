"""The strapdown path's cross-checks against the linear error model, for the tests only.

:func:`strapdown_navigation_errors` runs one system's full mechanisation with constant
sensor errors along the scenario's true motion, :func:`error_state_navigation_errors`
propagates the same errors through the error model's transition matrices, and
:func:`horizontal_position_m` reads a horizontal distance off either; the package itself
never needs them (its strapdown truth, :class:`drinsgen.truth.strapdown.StrapdownTruthSimulator`,
draws its sensor errors and noise as the error-state truth does).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from conftest import stages

from drinsgen.model.attitude import attitude_error, skew
from drinsgen.model.nominal import NominalModel
from drinsgen.model.scenario import Scenario, system_mounting
from drinsgen.truth.imu_samples import gauge_heights, increments
from drinsgen.truth.mechanisation import StrapdownSystem
from drinsgen.truth.strapdown import lever_arm, truth_navigation


def strapdown_navigation_errors(scenario: Scenario, system: int, bias_si: torch.Tensor,
                                initial_errors: torch.Tensor | None = None,
                                imu_rate_hz: float = 100.0, chunk_s: float = 3600.0,
                                backend: str = "compiled"):
    """Navigation errors at t_k = k·dt_s, k = 1 … T, of B strapdown solutions.

    Parameters
    ----------
    scenario : Scenario
        The scenario (T = ``n_steps``).
    system : {0, 1}
        0 for system 1, 1 for system 2.
    bias_si : (B, 6) float64
        Constant gyro drift (rad/s) and accelerometer bias (m/s²) in IMU axes.
    initial_errors : (B, 9) float64, optional
        φ (rad), δv (m/s), δL, δλ (rad), δh (m) at t = 0 (default zero).
    imu_rate_hz : float, default 100
        IMU sample rate (Hz): must give an even number of samples per filter step.
    chunk_s : float, default 3600
        Span of the IMU samples made at once (s).
    backend : str, default "compiled"
        The mechanisation's (:class:`StrapdownSystem`).

    Returns
    -------
    (B, T, 9) float64: [φ, δv, δL, δλ, δh], solution minus truth, SI.
    """
    sc = scenario
    B = bias_si.shape[0]
    dt = 1.0 / imu_rate_hz
    per_step = int(round(sc.dt_s / dt))
    if abs(per_step * dt - sc.dt_s) > 1e-9 * sc.dt_s or per_step % 2:
        raise ValueError(f"imu_rate_hz: {imu_rate_hz} must give an even number of samples "
                         f"per filter step ({sc.dt_s} s)")
    mount = system_mounting(sc, system)
    offset = sc.offsets_s[system]
    e0 = torch.zeros(B, 9, dtype=torch.float64) if initial_errors is None else \
        torch.as_tensor(initial_errors, dtype=torch.float64)
    c0, v0, p0 = truth_navigation(sc, system, torch.zeros(1, dtype=torch.float64))
    c_start = torch.linalg.matrix_exp(skew(-e0[:, :3])) @ c0
    sd = StrapdownSystem(B, dt, sc.vertical_damping_period_s, stages(backend).truth.mechanise)
    sd.start(c_start, v0 + e0[:, 3:6], p0 + e0[:, 6:9])
    n_total = sc.n_steps
    steps_chunk = max(1, int(round(chunk_s / sc.dt_s)))
    out = []
    for k0 in range(0, n_total, steps_chunk):
        n_out = min(steps_chunk, n_total - k0)
        t0 = k0 * sc.dt_s
        dth, dv = increments(sc.motion, sc.rotation, offset, mount, t0, n_out * per_step, dt,
                             lever_arm(sc, system))
        bias = np.broadcast_to(torch.as_tensor(bias_si, dtype=torch.float64).numpy()[:, None, :],
                               (B, n_out, 6))
        t_out = t0 + sc.dt_s * torch.arange(1, n_out + 1, dtype=torch.float64)
        gauge = gauge_heights(sc.motion, lever_arm(sc, system), t0, n_out * per_step // 2, 2 * dt)
        c, v, p = sd.run(dth.numpy(), dv.numpy(), bias, per_step, gauge.numpy())
        ct, vt, pt = truth_navigation(sc, system, t_out)
        phi = attitude_error(c, ct.unsqueeze(0))
        out.append(torch.cat([phi, v - vt, p - pt], -1))
    return torch.cat(out, 1)


def error_state_navigation_errors(scenario: Scenario, system: int, bias_si: torch.Tensor,
                                  initial_errors: torch.Tensor | None = None):
    """The same errors from the linear error model of :mod:`drinsgen.model.error_model`
    (the transition matrices of :class:`drinsgen.model.nominal.NominalModel`), no noise.

    Parameters
    ----------
    scenario : Scenario
        The scenario (T = ``n_steps``).
    system : {0, 1}
        0 for system 1, 1 for system 2.
    bias_si : (B, 6) float64
        Constant gyro drift (rad/s) and accelerometer bias (m/s²) in IMU axes.
    initial_errors : (B, 9) float64, optional
        φ (rad), δv (m/s), δL, δλ (rad), δh (m) at t = 0 (default zero).

    Returns
    -------
    (B, T, 9) float64: [φ, δv, δL, δλ, δh] at t_k = k·dt_s, k = 1 … T, SI.
    """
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
    """|δp_horizontal| in m from δL, δλ.

    Parameters
    ----------
    errors : (…, 9)
        Navigation errors [φ, δv, δL, δλ, δh], SI.
    lat_rad : float
        Latitude (rad).

    Returns
    -------
    (…): the horizontal position error (m), on a sphere of radius 6371 km.
    """
    r = 6.371e6
    return torch.sqrt((errors[..., 6] * r) ** 2 + (errors[..., 7] * r * math.cos(lat_rad)) ** 2)
