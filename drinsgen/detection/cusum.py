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

import torch

from .base import DetectorInput, DetectorMeta
from .settings import CusumSettings


class CusumDetector:
    """CUSUM on the estimates of filter ``settings.variant``.

    Parameters
    ----------
    settings : CusumSettings
        The filter variant, κ (σ_0), h (σ_0·s) and the settling time (s).
    """

    name = "cusum"
    isolates = True

    def __init__(self, settings: CusumSettings):
        self.s = settings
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
        u = theta / self.sigma0
        k, dt = self.s.drift_sigma, self.dt
        B, n, _ = u.shape
        g = torch.empty(B, n, 12, dtype=torch.float64, device=u.device)
        gp, gn = self.g_pos, self.g_neg
        # Page's recursion is sequential in time; each step is one vector operation over the batch
        inc_pos, inc_neg = (u - k) * dt, (-u - k) * dt
        # before the estimates settle (the filter's first half hour) the sums stay at zero
        settling = (chunk.t_s.to(u.device, torch.float64) < self.s.settle_s).view(1, -1, 1)
        inc_pos = inc_pos.masked_fill(settling, -float("inf"))
        inc_neg = inc_neg.masked_fill(settling, -float("inf"))
        h = self.s.threshold_sigma_s
        for j in range(n):
            gp = torch.clamp_min(gp + inc_pos[:, j], 0.0)
            gn = torch.clamp_min(gn + inc_neg[:, j], 0.0)
            g[:, j] = torch.maximum(gp, gn)
            # restart after an alarm (statistic > 1, decided as the tracker decides it): the
            # sums of an alarming run start again from zero
            keep = (g[:, j].amax(-1) / h <= 1.0).to(torch.float64).unsqueeze(-1)
            gp, gn = gp * keep, gn * keep
        self.g_pos, self.g_neg = gp, gn
        statistic, sensor = g.max(-1)
        return statistic / self.s.threshold_sigma_s, sensor


__all__ = ["CusumDetector"]
