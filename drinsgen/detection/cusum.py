"""Per-sensor two-sided CUSUM on the bias estimates: the classical quickest-change test.

With u_k(i) = θ̂_k(i) / σ_0(i), the estimate of sensor i in units of its bias stability,
and Δt the input step (Page's recursion, time-weighted)::

    g⁺_k = max(0, g⁺_{k−1} + (u_k − κ) Δt)
    g⁻_k = max(0, g⁻_{k−1} − (u_k + κ) Δt)

it alarms when max(g⁺, g⁻) > h for some sensor, which it isolates, and then restarts:
every sum of that run is set to zero after the alarming step (Page's repeated test;
Basseville & Nikiforov 1993, §2.2), so that each alarm is one crossing and the test is
armed again for the next change.  The sums start after
``settle_s``: the estimates' convergence from their prior is no change to detect.  The filter's estimate
of a constant bias settles at the bias (within its uncertainty), so a step of size δ in
σ_0 units (δ > κ) crosses h after about h / (δ − κ) seconds once the estimate has moved.
"""

from __future__ import annotations

import numpy as np
import torch

from .base import DetectorInput, DetectorMeta
from .settings import CusumSettings


def page_reference(theta: torch.Tensor, sigma0: torch.Tensor, drift_sigma: float, dt_s: float,
                   settling: torch.Tensor, g_pos: torch.Tensor, g_neg: torch.Tensor,
                   threshold: float):
    """Page's two-sided recursion over a chunk with its restart, step by step in PyTorch (the
    specification of :func:`page_compiled`).

    u_k = θ̂_k / σ_0,  a⁺_k = (u_k − κ) Δt,  a⁻_k = (−u_k − κ) Δt  (−∞ while settling),
    g⁺_k = max(0, g⁺_{k−1} + a⁺_k),  g⁻_k = max(0, g⁻_{k−1} + a⁻_k),  s_k = max_i
    max(g⁺_k(i), g⁻_k(i)) / h, and every sum of a trajectory set to zero after a step with
    s_k > 1.

    Parameters
    ----------
    theta : (B, n, 12) float64
        The bias estimates θ̂ (SI).
    sigma0 : (12,) float64
        σ_0 per sensor (SI).
    drift_sigma : float
        κ (σ_0).
    dt_s : float
        Δt (s).
    settling : (n,) bool
        The steps before the estimates settle: no increment.
    g_pos, g_neg : (B, 12) float64
        The sums before the chunk.
    threshold : float
        h (σ_0·s).

    Returns
    -------
    statistic : (B, n) float64
        s_k.
    sensor : (B, n) int64
        The sensor of the largest sum.
    g_pos, g_neg : (B, 12) float64
        The sums after the chunk.
    """
    u = theta / sigma0
    inc_pos, inc_neg = (u - drift_sigma) * dt_s, (-u - drift_sigma) * dt_s
    inc_pos = inc_pos.masked_fill(settling.view(1, -1, 1), -float("inf"))
    inc_neg = inc_neg.masked_fill(settling.view(1, -1, 1), -float("inf"))
    B, n, _ = inc_pos.shape
    g = torch.empty(B, n, inc_pos.shape[-1], dtype=torch.float64, device=inc_pos.device)
    gp, gn = g_pos, g_neg
    # Page's recursion is sequential in time; each step is one vector operation over the batch
    for j in range(n):
        gp = torch.clamp_min(gp + inc_pos[:, j], 0.0)
        gn = torch.clamp_min(gn + inc_neg[:, j], 0.0)
        g[:, j] = torch.maximum(gp, gn)
        # restart after an alarm (statistic > 1, decided as the tracker decides it): the
        # sums of an alarming run start again from zero
        keep = (g[:, j].amax(-1) / threshold <= 1.0).to(torch.float64).unsqueeze(-1)
        gp, gn = gp * keep, gn * keep
    statistic, sensor = g.max(-1)
    return statistic / threshold, sensor, gp, gn


def page_compiled(theta: torch.Tensor, sigma0: torch.Tensor, drift_sigma: float, dt_s: float,
                  settling: torch.Tensor, g_pos: torch.Tensor, g_neg: torch.Tensor,
                  threshold: float):
    """:func:`page_reference` by the CPU kernel :func:`drinsgen.kernels.cusum.page_cusum`,
    the trajectories in parallel: the same bits.

    Parameters
    ----------
    theta, sigma0, drift_sigma, dt_s, settling, g_pos, g_neg, threshold :
        As :func:`page_reference`, on the CPU.

    Returns
    -------
    As :func:`page_reference`.
    """
    from ..kernels.cusum import page_cusum
    B, n, _ = theta.shape
    gp, gn = (np.array(x.cpu().numpy(), dtype=np.float64, order="C") for x in (g_pos, g_neg))
    statistic, sensor = np.empty((B, n)), np.empty((B, n), np.int64)
    page_cusum(np.ascontiguousarray(theta.cpu().numpy()), np.ascontiguousarray(sigma0.cpu().numpy()),
               float(drift_sigma), float(dt_s), np.ascontiguousarray(settling.cpu().numpy()), gp, gn,
               float(threshold), statistic, sensor)
    return (torch.from_numpy(statistic), torch.from_numpy(sensor), torch.from_numpy(gp),
            torch.from_numpy(gn))


class CusumDetector:
    """CUSUM on the estimates of filter ``settings.variant``.

    Parameters
    ----------
    settings : CusumSettings
        The filter variant, κ (σ_0), h (σ_0·s) and the settling time (s).
    page : callable, default page_reference
        Page's recursion over a chunk (:func:`page_reference` or :func:`page_compiled`: the
        run's, :mod:`drinsgen.implementation`).
    """

    name = "cusum"
    isolates = True

    def __init__(self, settings: CusumSettings, page=page_reference):
        self.s = settings
        self.page = page
        self.description = (f"two-sided CUSUM per sensor on the {settings.variant} bias estimates "
                            f"(drift {settings.drift_sigma:g} sigma0, threshold "
                            f"{settings.threshold_sigma_s:g} sigma0 s), restarted after each alarm")

    def reset(self, meta: DetectorMeta) -> None:
        B = meta.n_trajectories
        self.dt = meta.dt_s
        self.sigma0 = torch.as_tensor(meta.sigma0, dtype=torch.float64)
        self.g_pos = torch.zeros(B, 12, dtype=torch.float64)
        self.g_neg = torch.zeros(B, 12, dtype=torch.float64)

    def update(self, chunk: DetectorInput):
        theta = chunk.filters[self.s.variant]["theta"].to(torch.float64)
        if self.g_pos.device != theta.device:  # the state follows the filter's device
            self.sigma0, self.g_pos, self.g_neg = (a.to(theta.device) for a in
                                                   (self.sigma0, self.g_pos, self.g_neg))
        # before the estimates settle (the filter's first half hour) the sums stay at zero
        settling = chunk.t_s.to(theta.device, torch.float64) < self.s.settle_s
        statistic, sensor, self.g_pos, self.g_neg = self.page(
            theta, self.sigma0, self.s.drift_sigma, self.dt, settling, self.g_pos, self.g_neg,
            self.s.threshold_sigma_s)
        return statistic, sensor


__all__ = ["CusumDetector", "page_reference", "page_compiled"]
