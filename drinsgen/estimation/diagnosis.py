"""Modified-Bayes fault detection and diagnosis with a confirmation stage (paper §2.2).

For each monitored parameter θ_i (the 12 estimated biases, in deg/h and µg) and a sliding
window of the last N estimates (eqs. 21-24)::

    σ_I²  = 1/(N-1) Σ (θ̂_{k-j} − θ_0)²        spread about the no-fault value
    σ_II² = 1/(N-1) Σ (θ̂_{k-j} − θ̄_k)²       spread about the window mean
    x = (σ_I² + σ_0²) / (σ_II² + σ_0²),   d_k(i) = x − ln x − 1

θ_0 is the no-fault value after the fine alignment, which removed its bias estimate: 0.
σ_0 is the no-fault spread of eq. 19 (the sensor's bias stability).  Adding it to both
variances is our reading of the "modified" test: without it a well-converged, nearly
constant estimate of a residual bias well inside the specification would give
σ_II → 0 and an unbounded d.  With it, d is a function of the deviation in units of σ_0,
and d > 100 needs |θ̄ − θ_0| ≳ 10.5 σ_0 with an estimate that is steady over the window.
Every monotone form of x gives the same decisions once the threshold is mapped.

Decision (eq. 25): H1 for sensor i when d_k(i) > threshold_i.  Confirmation (eqs. 26-27):
after a first crossing at τ̂ the alarm is confirmed if d stays above the threshold for the
whole confirmation time M (M/dt further samples); the isolated sensor is
argmax_i Σ_{k=τ̂}^{τ̂+M} d_k(i) and the declared time τ̂ + M.  If d drops below first, the
candidate is cancelled.

After a confirmed fault the verdict is latched (the first confirmed alarm is the verdict)
and monitoring goes on: d, the alarm state and the scores keep being computed for every
sensor, the filter is not reset, and later alarms are counted.

ROC scores: with W_k(i) = min of d(i) over the M+1 samples ending at k, an alarm is
confirmed at time k for threshold h exactly when W_k(i) > h for some i.  So
``score_pre(i) = max_{t_k < onset} W_k(i)`` and ``score_post(i) = max_{t_k ≥ onset} W_k(i)``
give, for every threshold h at once, "an alarm would have been confirmed before/after the
onset" as ``score > h``.  Running sums over the windows (:func:`sliding_sum`, carried across chunks by a short
history) give the window statistics; nothing is recomputed per step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..io.definitions import Verdicts
from ..model.limits import require_positive
from ..model.sensors import N_SENSORS, NO_FAULT


@dataclass(frozen=True)
class DiagnosisSettings:
    """The modified-Bayes test and its confirmation stage (paper §2.2, eqs. 21-27).

    Parameters
    ----------
    window_s : float
        N·dt, the sliding window of estimates (s).
    confirm_s : float
        M, the confirmation time (s): d stays above the threshold this long (eqs. 26-27).
    threshold : tuple of 12 float
        h_i of eq. 25 per sensor (sensor order), dimensionless like d. Given as one number
        (every sensor) or 12: stored as 12 floats either way, the one form the filter, the
        kernels and the stored configuration see (the paper: 100).
    sigma0_gyro_dph, sigma0_acc_ug : float
        σ_0, the no-fault spread of the gyro drift (deg/h) and accelerometer bias (µg)
        estimates (eq. 19).
    """

    window_s: float = 60.0
    confirm_s: float = 160.0
    threshold: tuple[float, ...] = (100.0,) * N_SENSORS
    sigma0_gyro_dph: float = 0.006
    sigma0_acc_ug: float = 80.0

    def __post_init__(self):
        # the one conversion of the threshold: a number, or 1 or 12 numbers, to 12 floats
        given = self.threshold
        try:
            values = np.asarray(given, dtype=np.float64) if not isinstance(given, (str, bytes)) else None
        except (TypeError, ValueError):
            values = None
        values = values.reshape(-1) if values is not None and values.ndim <= 1 else np.empty(0)
        if values.size == 1:
            values = np.full(N_SENSORS, values[0])
        if values.shape != (N_SENSORS,) or not np.isfinite(values).all():
            raise ValueError("diagnosis.threshold: one positive number or 12 positive numbers "
                             f"(sensor order), got {given!r}")
        object.__setattr__(self, "threshold", tuple(float(v) for v in values))

    def validate(self, dt_s: float):
        """Refuse settings the test cannot run with, naming the field.

        Parameters
        ----------
        dt_s : float
            The filter step (s): the window N = window_s / dt_s must hold two estimates.
        """
        if self.window_s < 2 * dt_s:
            raise ValueError(f"diagnosis.window_s: {self.window_s}; allowed: >= 2 filter steps "
                             f"({2 * dt_s:g} s)")
        require_positive("diagnosis.confirm_s", self.confirm_s, or_zero=True)
        if min(self.threshold) <= 0:
            raise ValueError("diagnosis.threshold: one positive number or 12 positive numbers "
                             f"(sensor order), got {list(self.threshold)!r}")
        require_positive("diagnosis.sigma0_gyro_dph", self.sigma0_gyro_dph)
        require_positive("diagnosis.sigma0_acc_ug", self.sigma0_acc_ug)

    @property
    def thresholds(self) -> np.ndarray:
        """h_i, (12,) float64 in sensor order."""
        return np.array(self.threshold)

    @property
    def sigma0(self) -> np.ndarray:
        return np.array([self.sigma0_gyro_dph] * 6 + [self.sigma0_acc_ug] * 6)


def diagnosis_function(var_i: torch.Tensor, var_ii: torch.Tensor, sigma0: torch.Tensor) -> torch.Tensor:
    """d = x − ln x − 1 with x = (σ_I² + σ_0²)/(σ_II² + σ_0²) (eq. 24, regularised).

    Parameters
    ----------
    var_i : (…) float64
        σ_I², the window's spread about the no-fault value (deg²/h² or µg²).
    var_ii : (…) float64
        σ_II², the window's spread about its mean, same units.
    sigma0 : (…) float64
        σ_0 (deg/h or µg), broadcast against the variances.

    Returns
    -------
    (…) float64: d ≥ 0.
    """
    x = (var_i + sigma0 ** 2) / (var_ii + sigma0 ** 2)
    return x - torch.log(x) - 1.0


def sliding_sum(x: torch.Tensor, length: int) -> torch.Tensor:
    """Sums of ``length`` consecutive samples along the last dimension, for every window
    that fits: shape (…, T - length + 1), entry j = x[j] + … + x[j + length - 1].

    Built from power-of-two partial sums (S_{b+1}[k] = S_b[k] + S_b[k - 2^b]) combined over
    the set bits of ``length``: every window is summed in the same order whatever precedes
    it, so the result does not depend on where the chunks of a run begin, unlike
    differences of one long cumulative sum.  O(T log length).

    Parameters
    ----------
    x : (…, T)
        Samples, time last.
    length : int
        Window length, 1 ≤ length ≤ T.

    Returns
    -------
    (…, T − length + 1), ``x.dtype``: the window sums.
    """
    T = x.shape[-1]
    levels, cur, span = [x], x, 1
    while 2 * span <= length:
        nxt = cur.clone()
        nxt[..., span:] = cur[..., span:] + cur[..., :-span]
        levels.append(nxt)
        cur, span = nxt, 2 * span
    out, offset = None, 0
    for b in range(len(levels) - 1, -1, -1):
        if length >> b & 1:
            part = levels[b][..., length - 1 - offset:T - offset]
            out = part if out is None else out + part
            offset += 1 << b
    return out


def sliding_min(x: torch.Tensor, length: int) -> torch.Tensor:
    """Minimum over the last ``length`` samples along the last dimension.

    Doubling: after step j, ``out[k]`` is the minimum of the 2^j samples ending at k; a
    last shifted minimum covers the remainder.  O(T log length) with contiguous slices.
    Positions before ``length - 1`` see only the samples that exist.

    Parameters
    ----------
    x : (…, T)
        Samples, time last.
    length : int
        Window length (≤ 1: ``x`` itself is returned).

    Returns
    -------
    (…, T), ``x.dtype``: entry k is min(x[max(0, k − length + 1)], …, x[k]).
    """
    if length <= 1:
        return x
    out, span = x.clone(), 1
    while 2 * span <= length:
        out[..., span:] = torch.minimum(out[..., span:], out[..., :-span])
        span *= 2
    rest = length - span
    if rest:
        out[..., rest:] = torch.minimum(out[..., rest:], out[..., :-rest])
    return out


class Confirmation:
    """The confirmation stage (eqs. 26-27) over a stream of diagnosis functions d.

    With M the confirmation time in samples, per sensor i and sample k::

        W_k(i) = min_{j=k−M..k} d_j(i)        (0 while fewer than M+1 samples exist)
        Σ_k(i) = Σ_{j=k−M..k} d_j(i)

    An alarm is confirmed at k for thresholds h exactly when W_k(i) > h_i for some i (d
    stayed above h_i for the M+1 samples ending at k, eq. 26), and it isolates
    argmax_i Σ_k(i) (eq. 27).  The one home of the stage in its reference form: the
    :class:`Diagnoser` and the Bayes detectors (:mod:`drinsgen.detection.bayes`) use it;
    the compiled diagnosis kernel (:mod:`drinsgen.kernels.diagnosis`) is tested equal to it.

    Parameters
    ----------
    confirm_steps : int
        M ≥ 0, the confirmation time in samples.
    batch : int
        B, the trajectories.
    device : torch.device or str
    """

    def __init__(self, confirm_steps: int, batch: int, device="cpu"):
        self.M = confirm_steps
        #: (B, 12, M) the last M values of d (zeros before the first sample)
        self.hist_d = torch.zeros(batch, N_SENSORS, confirm_steps, dtype=torch.float64,
                                  device=device)
        self.n_seen = 0

    def update(self, d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Consume the next n values of d.

        Parameters
        ----------
        d : (B, 12, n) float64
            The diagnosis function, time last.

        Returns
        -------
        window_min : (B, 12, n) float64
            W_k(i).
        window_sum : (B, 12, n) float64
            Σ_k(i).
        """
        M, n = self.M, d.shape[-1]
        dcat = torch.cat([self.hist_d, d], -1)  # the M previous values of d, then the chunk
        window_sum = sliding_sum(dcat, M + 1)
        window_min = sliding_min(dcat, M + 1)[..., M:]
        if self.n_seen < M:  # windows reaching before the first sample see only zeros
            early = (self.n_seen + torch.arange(n, device=d.device)) < M
            window_min = window_min.masked_fill(early, 0.0)
        self.hist_d = dcat[..., -M:] if M > 0 else dcat[..., :0]
        self.n_seen += n
        return window_min, window_sum


class Diagnoser:
    """Streaming modified-Bayes FDD over chunks of estimates θ̂ (B, n, 12) in deg/h and µg
    (eqs. 21-27).

    Parameters
    ----------
    settings : DiagnosisSettings
        The window, confirmation time, thresholds h_i and σ_0 (per sensor, deg/h and µg).
    dt_s : float
        The estimates' sample interval (s): N = max(2, round(window_s / dt_s)) and
        M = round(confirm_s / dt_s).
    onset_s : (B,) float64
        The fault onsets (s; NaN: none), for the pre- and post-onset verdicts and scores.
        The evaluation's split only: the decision itself never reads them.
    device : str or torch.device
        Where the state lives.
    step : callable
        The update's implementation, :func:`update_reference` or :func:`update_compiled`
        (keyword only).
    """

    def __init__(self, settings: DiagnosisSettings, dt_s: float, onset_s: np.ndarray,
                 device="cpu", *, step):
        self.s = settings
        self.dev = torch.device(device)
        #: the update's implementation: :func:`update_reference` or :func:`update_compiled`
        self.step = step
        f64 = dict(dtype=torch.float64, device=self.dev)
        self.N = max(2, int(round(settings.window_s / dt_s)))
        self.M = int(round(settings.confirm_s / dt_s))
        self.dt = dt_s
        B = len(onset_s)
        self.h = torch.as_tensor(settings.thresholds, **f64)
        self.sigma0 = torch.as_tensor(settings.sigma0, **f64)
        self.onset = torch.as_tensor(np.nan_to_num(onset_s, nan=np.inf), **f64)
        # before the first sample the windows see zeros (and d is not evaluated until N
        # estimates exist), so every chunk, the first included, has full histories
        self.hist_u = torch.zeros(B, N_SENSORS, self.N - 1, **f64)  # last N-1 estimates
        self.confirmation = Confirmation(self.M, B, self.dev)
        # the compiled update also carries the run lengths of d > h per sensor
        self.run = torch.zeros(B, N_SENSORS, dtype=torch.long, device=self.dev)
        self.alarm_state = torch.zeros(B, dtype=torch.bool, device=self.dev)
        self.n_seen = 0
        self.v_alarm = torch.zeros(B, dtype=torch.bool, device=self.dev)
        self.v_sensor = torch.full((B,), NO_FAULT, dtype=torch.long, device=self.dev)
        self.v_time = torch.full((B,), float("nan"), **f64)
        self.p_alarm = torch.zeros(B, dtype=torch.bool, device=self.dev)
        self.p_sensor = torch.full((B,), NO_FAULT, dtype=torch.long, device=self.dev)
        self.p_time = torch.full((B,), float("nan"), **f64)
        self.n_alarms = torch.zeros(B, dtype=torch.long, device=self.dev)
        self.n_alarms_pre = torch.zeros(B, dtype=torch.long, device=self.dev)
        self.score_pre = torch.zeros(B, N_SENSORS, **f64)
        self.score_post = torch.zeros(B, N_SENSORS, **f64)
        #: (B, n) the last chunk's confirmation statistic max_i W_k(i) / h_i: an alarm is
        #: confirmed at k iff it exceeds 1 (the operating curve is drawn from it)
        self.statistic = None

    def update(self, theta: torch.Tensor, t_s: torch.Tensor, unit: torch.Tensor | None = None) -> torch.Tensor:
        """Consume one chunk of estimates (by :attr:`step`).

        Parameters
        ----------
        theta : (B, n, 12)
            The bias estimates θ̂, sensor order, in deg/h and µg, or such that θ̂ / unit is
            (the pipeline passes the filter's SI estimates with ``unit = sensor_unit_si``,
            and the compiled update divides as it reads them).
        t_s : (n,) float64
            The samples' times (s).
        unit : (12,) or None
            The estimates' unit, see ``theta`` (None: already deg/h and µg).

        Returns
        -------
        (B, n, 12) float64: the diagnosis function d_k(i) (eq. 24).
        """
        return self.step(self, theta, t_s, unit)

    @property
    def hist_d(self) -> torch.Tensor:
        """(B, 12, M) the last M values of d (the confirmation stage's history)."""
        return self.confirmation.hist_d

    def verdicts(self) -> Verdicts:
        c = lambda x: x.cpu().numpy()  # noqa: E731
        return Verdicts(c(self.v_alarm), c(self.v_sensor), c(self.v_time), c(self.p_alarm),
                        c(self.p_sensor), c(self.p_time), c(self.n_alarms), c(self.n_alarms_pre),
                        c(self.score_pre), c(self.score_post))


def update_reference(dg: Diagnoser, theta: torch.Tensor, t_s: torch.Tensor, unit=None) -> torch.Tensor:
    """:meth:`Diagnoser.update` in eager PyTorch, written as the equations read: the
    specification of :func:`update_compiled`.

    Parameters
    ----------
    dg : Diagnoser
        The diagnoser, whose histories, alarm state, verdicts and scores advance.
    theta : (B, n, 12)
        The bias estimates θ̂, sensor order, in deg/h and µg, or such that θ̂ / unit is.
    t_s : (n,) float64
        The samples' times (s).
    unit : (12,) or None
        The estimates' unit (None: already deg/h and µg).

    Returns
    -------
    (B, n, 12) float64: d_k(i) (eq. 24; 0 until N estimates exist).
    """
    if unit is not None:
        theta = theta / unit.to(theta.device)
    # time last: every sliding operation then runs over contiguous memory
    u = theta.to(dg.dev, torch.float64).transpose(1, 2).contiguous()  # (B, 12, n); θ_0 = 0
    B, _, n = u.shape
    N = dg.N
    cat = torch.cat([dg.hist_u, u], -1)  # the N-1 previous estimates, then the chunk
    s1 = sliding_sum(cat, N)
    s2 = sliding_sum(cat * cat, N)
    var_i = s2 / (N - 1)
    var_ii = ((s2 - s1 * s1 / N) / (N - 1)).clamp(min=0.0)
    d = diagnosis_function(var_i, var_ii, dg.sigma0.view(1, -1, 1))
    full = (dg.n_seen + torch.arange(1, n + 1, device=dg.dev)) >= N
    d = d * full
    dg.hist_u = cat[..., -(N - 1):]

    wmin, window_sum = dg.confirmation.update(d)
    h = dg.h.view(1, -1, 1)
    confirmed = (wmin > h).any(1)  # (B, n) alarm state (eq. 26)

    dg.statistic = (wmin / h).amax(1).clamp(min=0.0)
    pre = t_s.to(dg.dev).view(1, n) < dg.onset.view(B, 1)  # (B, n)
    dg.score_pre = torch.maximum(dg.score_pre, wmin.masked_fill(~pre.unsqueeze(1), 0.0).amax(-1))
    dg.score_post = torch.maximum(dg.score_post, wmin.masked_fill(pre.unsqueeze(1), 0.0).amax(-1))

    prev = torch.cat([dg.alarm_state.view(B, 1), confirmed[:, :-1]], 1)
    rising = confirmed & ~prev
    dg.n_alarms += rising.sum(1)
    dg.n_alarms_pre += (rising & pre).sum(1)
    dg.alarm_state = confirmed[:, -1]

    t = t_s.to(dg.dev, torch.float64)
    latch(confirmed, window_sum, t, dg.v_alarm, dg.v_sensor, dg.v_time)
    latch(confirmed & ~pre, window_sum, t, dg.p_alarm, dg.p_sensor, dg.p_time)
    dg.n_seen += n
    return d.transpose(1, 2)


def update_compiled(dg: Diagnoser, theta: torch.Tensor, t_s: torch.Tensor, unit=None) -> torch.Tensor:
    """The same update in one call of :func:`drinsgen.kernels.diagnosis.diagnose_chunk`,
    which advances the histories in place (CPU).

    Parameters and returns as :func:`update_reference`.
    """
    from ..kernels import diagnosis as kernel
    th = np.ascontiguousarray(theta.cpu().numpy(), dtype=np.float64)
    B, n, _ = th.shape
    unit = np.ones(N_SENSORS) if unit is None else unit.cpu().numpy().astype(np.float64)
    d = torch.empty(B, n, N_SENSORS, dtype=torch.float64)
    dg.statistic = torch.empty(B, n, dtype=torch.float64)
    t = t_s.to(torch.float64).contiguous()
    pre = (t.view(1, n) < dg.onset.view(B, 1)).contiguous()
    test = kernel.BayesTest(dg.N, dg.M, dg.h.numpy(), dg.sigma0.numpy())
    # the arrays share their memory with the state tensors: updated in place
    state = kernel.DiagnosisState(*(getattr(dg, f).numpy() for f in (
        "hist_u", "hist_d", "run", "alarm_state", "v_alarm", "v_sensor", "v_time", "p_alarm",
        "p_sensor", "p_time", "n_alarms", "n_alarms_pre", "score_pre", "score_post")))
    kernel.diagnose_chunk(th, unit, test, state, dg.n_seen, pre.numpy(), t.numpy(),
                          d.numpy(), dg.statistic.numpy())
    dg.n_seen += n
    return d


def latch(events, window_sum, t, flag, sensor, time):
    """Record the first event of every trajectory that has none yet (in place): its time
    and the isolated sensor argmax_i Σ_k(i) (eq. 27).

    Parameters
    ----------
    events : (B, n) bool
        The events of the chunk (a confirmed alarm state, possibly restricted).
    window_sum : (B, 12, n) float64
        Σ_k(i), d summed over the confirmation window ending at k.
    t : (n,) float64
        The samples' times (s).
    flag : (B,) bool
        Whether a trajectory has its event; set.
    sensor : (B,) int64
        The isolated sensor; written where new.
    time : (B,) float64
        The event's time (s); written where new.
    """
    new = events.any(1) & ~flag
    if not bool(new.any()):
        return
    first = torch.argmax(events.to(torch.int8), 1)  # first True per row
    rows = torch.nonzero(new).squeeze(1)
    k = first[rows]
    sensor[rows] = torch.argmax(window_sum[rows, :, k], -1)
    time[rows] = t[k]
    flag[rows] = True


__all__ = ["DiagnosisSettings", "diagnosis_function", "sliding_sum", "sliding_min", "Confirmation",
           "Diagnoser", "update_reference", "update_compiled"]
