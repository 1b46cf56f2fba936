"""Windowed χ² test on the normalised innovation squared: a detection baseline that needs
no model of the faults.

For a consistent filter the innovations γ_k are white with covariance S_k, so
q_k = γ_kᵀ S_k⁻¹ γ_k ~ χ²(m) and the sum over a window of N steps ~ χ²(mN).  The test is
decided on consecutive, disjoint windows (at steps k = N, 2N, …): it alarms when a window
sum exceeds c = F⁻¹_{χ²(mN)}(1 − α), with α = r · N dt / 3600, so that a consistent
filter gives r false alarms per hour.  (Deciding at every step on the sliding window would
raise the rate many times over: on ``paper_table2`` the KF's sliding test at a nominal
0.01/h alarmed 0.22 times per fault-free hour.)  Between decisions the statistic is 0.  A fault shows as a burst of large
innovations until the filter's bias estimate takes it up.  It detects; to isolate, it
waits ``isolation_lag_s`` = L after the window that exceeds c and names the sensor whose
bias estimate moved most from that window's start, in units of that sensor's bias
stability σ_0 (at the window's end the estimates have barely begun to move).  So its
statistic at step k is the window statistic of step k − L and its sensor
argmax_i |θ̂_k(i) − θ̂_{k−L−N}(i)| / σ_0(i): every alarm is declared L after its window.
"""

from __future__ import annotations


import torch

from ..estimation.diagnosis import sliding_sum
from .base import DetectorInput, DetectorMeta, LagBuffer
from .settings import Chi2Settings


class Chi2Detector:
    """χ² test on the NIS of filter ``settings.variant``.

    Parameters
    ----------
    settings : Chi2Settings
        Filter variant, window (s), nominal false-alarm rate (1/h), isolation lag (s).
    n_obs : int
        m, the observation components (9).
    """

    name = "chi2"
    isolates = True

    def __init__(self, settings: Chi2Settings, n_obs: int = 9):
        self.s, self.m = settings, n_obs
        self.description = (f"windowed chi-square test on the {settings.variant} filter's normalised "
                            f"innovation ({settings.window_s:g} s window, nominal "
                            f"{settings.false_alarm_per_h:g} false alarms/h); isolation by the "
                            f"largest {settings.isolation_lag_s:g} s change of a bias estimate")

    def reset(self, meta: DetectorMeta) -> None:
        s = self.s
        #: steps of the filter per input sample: a stored interval mean of q over w steps
        #: carries w steps' worth of χ² degrees of freedom
        self.w = meta.steps_per_sample if meta.sample_is_mean else 1
        self.N = max(1, int(round(s.window_s / meta.dt_s)))
        alpha = s.false_alarm_per_h * s.window_s / 3600.0
        # χ²'s upper quantile, chdtri(k, α) = F⁻¹_{χ²_k}(1 − α): what scipy.stats.chi2.isf
        # returns, without the 0.6 s import of scipy.stats; here, so that the commands need
        # not import scipy to start
        from scipy.special import chdtri
        self.critical = float(chdtri(self.m * self.N * self.w, alpha))
        self.hist = torch.zeros(meta.n_trajectories, self.N - 1, dtype=torch.float64)
        lag = max(1, int(round(s.isolation_lag_s / meta.dt_s)))
        self.statistic_lag = LagBuffer(lag)
        self.lag = LagBuffer(lag + self.N)  # from the start of the window that alarms
        self.sigma0 = torch.as_tensor(meta.sigma0, dtype=torch.float64)
        self.n_seen = 0

    def update(self, chunk: DetectorInput):
        f = chunk.filters[self.s.variant]
        q = f["nis"].to(torch.float64) * self.w
        if self.hist.device != q.device:  # the state follows the filter's device
            self.hist, self.sigma0 = self.hist.to(q.device), self.sigma0.to(q.device)
        cat = torch.cat([self.hist, q], 1)
        window = sliding_sum(cat, self.N)
        self.hist = cat[:, cat.shape[1] - (self.N - 1):]
        n = q.shape[1]
        decided = (self.n_seen + torch.arange(1, n + 1, device=q.device)) % self.N == 0  # the windows' ends
        window = torch.where(decided, window, torch.zeros((), dtype=window.dtype))
        self.n_seen += n
        theta = f["theta"].to(torch.float64)
        change = (theta - self.lag.lagged(theta)).abs() / self.sigma0
        statistic = self.statistic_lag.lagged((window / self.critical).unsqueeze(-1)).squeeze(-1)
        return statistic, torch.argmax(change, -1)


__all__ = ["Chi2Detector"]
