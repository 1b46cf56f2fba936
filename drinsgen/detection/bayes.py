"""The paper's detector as a :class:`~drinsgen.detection.base.Detector`: the modified-Bayes
test with its confirmation stage (:mod:`drinsgen.estimation.diagnosis`) on the bias
estimates of one filter variant (``rnstf_bayes`` is the paper's, ``stf_bayes`` and
``kf_bayes`` the same test behind the classical STF and the plain Kalman filter).

Its normalised statistic is the confirmation statistic of the diagnosis module,
s_k = max_i W_k(i) / h_i with W_k(i) the minimum of d(i) over the M+1 samples ending at
k: an alarm is confirmed exactly when s_k > 1, and the sensor it isolates is
argmax_i Σ_{j=k−M}^{k} d_j(i).  So the verdicts the :class:`AlarmTracker` forms from these
series are the :class:`~drinsgen.estimation.diagnosis.Diagnoser`'s own (tested), and the
first passages give the test's operating characteristic over its threshold.
"""

from __future__ import annotations

import numpy as np
import torch

from ..estimation.diagnosis import Confirmation, Diagnoser, DiagnosisSettings, update_reference
from .base import DetectorInput, DetectorMeta


class BayesDetector:
    """Modified-Bayes test on the estimates of filter ``variant``.

    Parameters
    ----------
    name : str
        ``<variant>_bayes``.
    variant : {"kf", "stf", "rnstf"}
        The filter whose estimates θ̂ are tested.
    settings : DiagnosisSettings
        Window, confirmation time, thresholds h_i and σ_0.
    step : callable
        The modified-Bayes update (:func:`~drinsgen.estimation.diagnosis.update_compiled` or
        :func:`~drinsgen.estimation.diagnosis.update_reference`), for d when no d comes with
        the input.
    """

    isolates = True

    def __init__(self, name: str, variant: str, settings: DiagnosisSettings, step=update_reference):
        self.name, self.variant, self.settings, self.step = name, variant, settings, step
        self.description = (f"modified-Bayes test with confirmation (window {settings.window_s:g} s, "
                            f"confirmation {settings.confirm_s:g} s) on the {variant} estimates")

    def reset(self, meta: DetectorMeta) -> None:
        B = meta.n_trajectories
        self.M = int(round(self.settings.confirm_s / meta.dt_s))
        self.h = torch.as_tensor(self.settings.thresholds, dtype=torch.float64)
        # its own d only when the input brings none; it is label-blind (no onsets: the
        # Diagnoser's verdicts are not used here, its d is)
        self.diagnoser = Diagnoser(self.settings, meta.dt_s, np.full(B, np.inf), step=self.step)
        self.confirmation = Confirmation(self.M, B)

    def update(self, chunk: DetectorInput):
        f = chunk.filters[self.variant]
        d = f.get("d")
        if d is None:
            d = self.diagnoser.update(f["theta"], chunk.t_s)
        d = d.transpose(1, 2).to(torch.float64)  # (B, 12, n): time last, as the windows run
        wmin, window_sum = self.confirmation.update(d)
        h = self.h.view(1, -1, 1)
        confirmed = (wmin > h).any(1)
        statistic = (wmin / h).amax(1)
        sensor = torch.argmax(window_sum, 1)
        return statistic, sensor, confirmed


__all__ = ["BayesDetector"]
