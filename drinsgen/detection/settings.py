"""Settings of the built-in detectors (``detection`` in the config).

Declared here once: the schema (:mod:`drinsgen.schema`) derives its nodes from these
dataclasses, and :func:`drinsgen.config.build_run_config` builds and validates them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: every built-in detector that can run in the generating pass (``detectors=[...]``):
#: the modified-Bayes test on the estimates of each filter variant, a windowed χ² test on
#: the normalised innovation, a per-sensor CUSUM on the bias estimates and the generalised
#: likelihood ratio test for a bias step on the Kalman filter's innovations
IN_PASS = ("rnstf_bayes", "stf_bayes", "kf_bayes", "chi2", "cusum", "glr")
#: detectors that run only over a stored dataset (``drinsgen-detect``), each from a model
#: fitted on another dataset first: the learned classifier on the filter's outputs, the
#: sequence model (a causal TCN) and the ruptures window detector on the observations z
OFFLINE_ONLY = ("learned", "sequence", "window")
DETECTORS = IN_PASS + OFFLINE_ONLY
VARIANT_OF = {"rnstf_bayes": "rnstf", "stf_bayes": "stf", "kf_bayes": "kf"}


@dataclass(frozen=True)
class Chi2Settings:
    """Windowed χ² test on the normalised innovation squared (NIS) γᵀS⁻¹γ of one filter.

    Over a window of N = ``window_s``/dt steps the NIS sum of a consistent filter is
    χ²(9N); decided on consecutive disjoint windows, the test alarms when it exceeds the
    quantile whose tail probability α makes the expected false-alarm rate
    ``false_alarm_per_h`` (α = rate · window_s / 3600).  Isolation: the sensor whose bias estimate changed most,
    in units of its bias stability σ_0, from the start of the window that exceeds the
    threshold to ``isolation_lag_s`` after its end (the alarm is declared then)."""

    variant: str = "kf"
    window_s: float = 120.0
    false_alarm_per_h: float = 0.01
    isolation_lag_s: float = 120.0

    def validate(self, dt_s: float) -> None:
        """Refuse, naming the field and the allowed values, a setting the test cannot run
        with: an unknown variant, a window or isolation lag shorter than a step, or a rate
        whose per-window probability α = rate · window_s / 3600 is not in (0, 1).

        Parameters
        ----------
        dt_s : float
            The input step (s): the filter step in the generating pass, the stored
            interval over a stored dataset.
        """
        from ..estimation.filter import VARIANTS
        if self.variant not in VARIANTS:
            raise ValueError(f"detection.chi2.variant: {self.variant!r}; allowed: {', '.join(VARIANTS)}")
        if self.window_s < dt_s:
            raise ValueError(f"detection.chi2.window_s: {self.window_s}; allowed: >= sim.dt_s ({dt_s:g} s)")
        if not 0 < self.false_alarm_per_h * self.window_s / 3600.0 < 1:
            raise ValueError(f"detection.chi2.false_alarm_per_h: {self.false_alarm_per_h}; allowed: "
                             f"> 0 and < 3600 / window_s")
        if self.isolation_lag_s < dt_s:
            raise ValueError(f"detection.chi2.isolation_lag_s: {self.isolation_lag_s}; allowed: "
                             f">= sim.dt_s ({dt_s:g} s)")


@dataclass(frozen=True)
class CusumSettings:
    """Two-sided CUSUM per sensor on the bias estimates of one filter, in units of σ_0.

    u_k = θ̂_k / σ_0;  g⁺_k = max(0, g⁺_{k-1} + (u_k − κ) Δt);  g⁻_k = max(0, g⁻_{k-1} − (u_k + κ) Δt);
    alarm when max(g⁺, g⁻) > h (σ_0·s) for any sensor, which it isolates.  κ is the drift
    allowance (about half the smallest shift to detect quickly, in σ_0); weighting each
    increment by the time step Δt keeps h the same whatever the input rate."""

    variant: str = "rnstf"
    drift_sigma: float = 5.0
    threshold_sigma_s: float = 600.0
    #: the sums are held at 0 for this long after the start: the estimates converge first
    settle_s: float = 1800.0

    def validate(self, dt_s: float) -> None:
        """Refuse, naming the field and the allowed values, an unknown variant, a drift
        allowance κ or threshold h that is not positive, or a negative settling time.

        Parameters
        ----------
        dt_s : float
            The input step (s) (unused by these checks; the signature every detector's
            settings share).
        """
        from ..estimation.filter import VARIANTS
        if self.variant not in VARIANTS:
            raise ValueError(f"detection.cusum.variant: {self.variant!r}; allowed: {', '.join(VARIANTS)}")
        if not self.drift_sigma > 0:
            raise ValueError(f"detection.cusum.drift_sigma: {self.drift_sigma}; allowed: > 0")
        if self.settle_s < 0:
            raise ValueError(f"detection.cusum.settle_s: {self.settle_s}; allowed: >= 0")
        if not self.threshold_sigma_s > 0:
            raise ValueError(f"detection.cusum.threshold_sigma_s: {self.threshold_sigma_s}; allowed: > 0")


@dataclass(frozen=True)
class GlrSettings:
    """Generalised likelihood ratio test (Willsky & Jones 1976) for a step of one sensor's
    bias on the plain Kalman filter's innovations (:mod:`drinsgen.detection.glr`).

    Candidate onsets every ``onset_step_s`` inside the last ``window_s`` (M = window_s /
    onset_step_s of them), 12 sensors; the threshold h on max l is the χ²₁ quantile that
    bounds the false alarms of a consistent filter by ``false_alarm_per_h`` (union bound
    over the 12·M hypotheses and the steps of an hour).  Isolation: an alarm is declared
    ``isolation_lag_s`` after the statistic crosses h, naming the sensor of the largest
    ratio then (right after the onset the two systems' same-axis sensors have nearly the
    same signature; the rotation offset separates them within minutes); 0 names it at once."""

    window_s: float = 1800.0
    onset_step_s: float = 60.0
    false_alarm_per_h: float = 0.01
    isolation_lag_s: float = 120.0

    def validate(self, dt_s: float) -> None:
        """Refuse, naming the field and the allowed values, a window or onset step that is
        not a whole multiple of the step (or an onset step longer than the window), an
        isolation lag that is neither 0 nor such a multiple, or a rate outside
        (0, 3600 / dt_s).

        Parameters
        ----------
        dt_s : float
            The filter step (s).
        """
        for key in ("window_s", "onset_step_s"):
            v = getattr(self, key)
            if v < dt_s or abs(v / dt_s - round(v / dt_s)) > 1e-9:
                raise ValueError(f"detection.glr.{key}: {v}; allowed: a whole multiple of "
                                 f"sim.dt_s ({dt_s:g} s)")
        if self.onset_step_s > self.window_s:
            raise ValueError(f"detection.glr.onset_step_s: {self.onset_step_s}; allowed: "
                             f"<= detection.glr.window_s ({self.window_s:g} s)")
        if self.isolation_lag_s < 0 or abs(self.isolation_lag_s / dt_s - round(self.isolation_lag_s / dt_s)) > 1e-9:
            raise ValueError(f"detection.glr.isolation_lag_s: {self.isolation_lag_s}; allowed: 0 or "
                             f"a whole multiple of sim.dt_s ({dt_s:g} s)")
        if not 0 < self.false_alarm_per_h < 3600.0 / dt_s:
            raise ValueError(f"detection.glr.false_alarm_per_h: {self.false_alarm_per_h}; "
                             f"allowed: > 0 and < 3600 / sim.dt_s")


@dataclass(frozen=True)
class DetectionSettings:
    chi2: Chi2Settings = field(default_factory=Chi2Settings)
    cusum: CusumSettings = field(default_factory=CusumSettings)
    glr: GlrSettings = field(default_factory=GlrSettings)


__all__ = ["IN_PASS", "OFFLINE_ONLY", "DETECTORS", "VARIANT_OF", "Chi2Settings", "CusumSettings",
           "GlrSettings", "DetectionSettings"]
