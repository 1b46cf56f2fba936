"""The generalised likelihood ratio (GLR) test for a bias step of one of the 12 sensors
(Willsky & Jones 1976, IEEE TAC 21(1); the bank of :mod:`drinsgen.estimation.glr`), on the
innovations of the plain Kalman filter (``kf`` variant).

A step ν of sensor i's bias at step θ is a jump ν f_i of the 30-state model, f_i the unit
vector of that bias state (random constant in the filter's model).  Through the filter's
own Φ, K and H it adds G_i(k; θ) ν to the innovation γ_k; with S_k = L_k L_kᵀ,

    d_i(k; θ) = Σ_{j=θ}^{k} G_iᵀ S⁻¹ γ_j,   C_i(k; θ) = Σ_{j=θ}^{k} G_iᵀ S⁻¹ G_i,
    l_i(k; θ) = d_i² / C_i  (χ²₁ for a fixed θ and i without a fault),   ν̂ = d_i / C_i,

and the statistic is s_k = max_{θ, i} l_i(k; θ) / h over the candidate onsets θ every
``onset_step_s`` within the last ``window_s`` (M of them) and the 12 sensors; the sensor of
the maximum ``isolation_lag_s`` after the crossing is blamed (the alarm is declared then).
h is the χ²₁ quantile whose tail, by the union bound over the 12·M
hypotheses of a step and the steps of an hour, keeps a consistent filter's false alarms
below ``false_alarm_per_h`` (:func:`~drinsgen.estimation.glr.chi2_threshold`).

What it reads: the nominal model's Φ_k of each chunk (the navigation computer's own: the
encoder angles, the ship's nominal motion and the IMU specification), and the ``kf``
filter's innovations γ_k.  The plain Kalman filter's gains do not depend on the data, so
K_k and S_k are recomputed here once for the batch (:class:`~drinsgen.estimation.glr.
KalmanGains`, the filter's own recursion in float64) and only d is per trajectory.  The
truth and the labels are never read.  It needs every filter step (the full innovation
vector and Φ), so it runs in the generating pass only.

Cost per step: the responses 12·M·(30² + 2·9·30) multiply-adds once for the batch, and
12·M·9 per trajectory for d with the maximum over the 12·M ratios; the eager bank at the
default M = 30 (1800 s window, 60 s grid) added 23–84 µs per trajectory-step to the pass
at B = 1000 (docs/glr.md): at that size the per-trajectory d and the maximum, not the
Python loop, take most of it.
"""

from __future__ import annotations

import torch

from ..estimation.glr import REFERENCE, GlrSteps, JumpGlr, KalmanGains, bias_signatures, chi2_threshold
from .base import DetectorInput, DetectorMeta, LagBuffer
from .settings import GlrSettings

#: the filter variant whose innovations the test reads (its gains are the same for the batch)
VARIANT = "kf"


class GlrDetector:
    """GLR bias-step test with isolation over the 12 sensors' signatures.

    Parameters
    ----------
    settings : GlrSettings
        Window (s), onset grid (s), nominal false-alarm rate (1/h).
    steps : GlrSteps, default the eager references
        The gains' recursion and the bank's update (:data:`drinsgen.estimation.glr.COMPILED`
        on the CPU: the run's, :mod:`drinsgen.implementation`).
    """

    name = "glr"
    isolates = True

    def __init__(self, settings: GlrSettings, steps: GlrSteps = REFERENCE):
        self.s = settings
        self.steps = steps
        self.description = (f"generalised likelihood ratio test (Willsky & Jones) for a bias step "
                            f"on the kf filter's innovations, onsets every {settings.onset_step_s:g} s "
                            f"within {settings.window_s:g} s, nominal {settings.false_alarm_per_h:g} "
                            f"false alarms/h; isolation by the sensor of the largest ratio "
                            f"{settings.isolation_lag_s:g} s after the crossing")

    def reset(self, meta: DetectorMeta) -> None:
        if meta.nominal is None or meta.filter_settings is None or meta.steps_per_sample != 1:
            raise ValueError("detector: glr needs the filter's transition Φ and innovations at "
                             "every filter step; run it in the generating pass (detectors=[glr])")
        s = self.s
        self.gains = KalmanGains(meta.filter_settings, meta.nominal, step=self.steps.gains)
        window = int(round(s.window_s / meta.dt_s))
        every = int(round(s.onset_step_s / meta.dt_s))
        self.bank = JumpGlr(bias_signatures(self.gains.filter), window, meta.n_trajectories,
                            onset_every=every, device=meta.nominal.device, step=self.steps.bank)
        self.threshold = chi2_threshold(s.false_alarm_per_h, meta.dt_s, 12 * self.bank.n_slots)
        #: γ in the filter's scaled units (SI / OBS_SCALE), as K and S are
        self.gamma_scale = self.gains.filter.dz
        lag = int(round(s.isolation_lag_s / meta.dt_s))
        self.lag = LagBuffer(lag) if lag else None

    def update(self, chunk: DetectorInput):
        if chunk.phi is None:
            raise ValueError("detector: glr needs the chunk's transition Φ (DetectorInput.phi)")
        phi, gain, chol = self.gains.run(chunk.phi)
        gamma = chunk.filters[VARIANT]["residual"].to(torch.float64) / self.gamma_scale
        out = self.bank.update(phi, self.gains.h, gain, chol, gamma)
        statistic = out.statistic / self.threshold
        if self.lag is not None:  # declared L later, naming the sensor of the maximum then
            statistic = self.lag.lagged(statistic.unsqueeze(-1)).squeeze(-1)
        return statistic, out.direction


__all__ = ["GlrDetector", "VARIANT"]
