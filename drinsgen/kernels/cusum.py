"""Compiled CPU kernel of the per-sensor CUSUM (:mod:`drinsgen.detection.cusum`): Page's
recursion over a chunk, with its restart after each alarm.

The eager recursion is sequential in time and runs a handful of PyTorch calls per step on
(B, 12) arrays, so its cost is the calls', not the arithmetic's; here each trajectory runs
its steps in one loop, the trajectories in parallel, its increments formed as it goes.  The
operations are the reference's in its order (the division by σ_0, the increments, one
addition, one clamp, one maximum per sum and step, the division by h, the multiplication of
the sums by the restart's 0 or 1), so the numbers are its bits: IEEE arithmetic, no
reassociation, NaN propagated as PyTorch's ``maximum`` and ``max`` do.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .compiler import kernel  # first: the code generator's settings


@kernel(parallel=True)
def page_cusum(theta, sigma0, drift, dt, settling, g_pos, g_neg, threshold, statistic, sensor):
    """Page's two-sided recursion over a chunk, every trajectory in parallel, in place.

    u_k = θ̂_k / σ_0,  a⁺_k = (u_k − κ) Δt,  a⁻_k = (−u_k − κ) Δt  (−∞ while settling),
    g⁺_k = max(0, g⁺_{k−1} + a⁺_k),  g⁻_k = max(0, g⁻_{k−1} + a⁻_k),
    g_k(i) = max(g⁺_k(i), g⁻_k(i)),  s_k = max_i g_k(i) / h  (the first i of the maximum),
    and every sum of the trajectory times 0 after a step with s_k > 1 (or NaN), times 1
    otherwise.

    Parameters
    ----------
    theta : (B, n, m) float64
        The bias estimates θ̂ (SI).
    sigma0 : (m,) float64
        σ_0 per sensor (SI).
    drift, dt : float
        κ (σ_0) and Δt (s).
    settling : (n,) bool
        The steps before the settling time, whose increments are −∞.
    g_pos, g_neg : (B, m) float64
        The sums before the chunk; after it on return.
    threshold : float
        h (σ_0·s).
    statistic : (B, n) float64
        Out: s_k.
    sensor : (B, n) int64
        Out: the sensor of the maximum.
    """
    B, n, m = theta.shape
    for b in prange(B):
        gp, gn = g_pos[b], g_neg[b]
        for j in range(n):
            best = 0.0
            arg = 0
            for i in range(m):
                u = theta[b, j, i] / sigma0[i]
                a_pos = (u - drift) * dt
                a_neg = (-u - drift) * dt
                if settling[j]:
                    a_pos = a_neg = -np.inf
                p = gp[i] + a_pos
                if p < 0.0:  # torch.clamp_min: NaN stays NaN
                    p = 0.0
                q = gn[i] + a_neg
                if q < 0.0:
                    q = 0.0
                gp[i] = p
                gn[i] = q
                g = q if (q != q or q > p) else p  # torch.maximum: NaN if either is
                if i == 0 or (best == best and (g != g or g > best)):  # the first maximum or NaN
                    best = g
                    arg = i
            s = best / threshold
            statistic[b, j] = s
            sensor[b, j] = arg
            keep = 1.0 if s <= 1.0 else 0.0
            for i in range(m):
                gp[i] = gp[i] * keep
                gn[i] = gn[i] * keep


__all__ = ["page_cusum"]
