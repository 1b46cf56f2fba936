"""The detector interface and the bookkeeping that turns a detector's output into verdicts.

A detector sees, chunk by chunk, only what the integrated navigation computer has: the
observations z and what its filters make of them (:class:`DetectorInput`).  It answers
every step with a *normalised statistic* s_k (it alarms when s_k > 1) and the sensor it
would blame (−1 if it does not isolate)::

    class Detector(Protocol):
        name: str
        isolates: bool
        def reset(self, meta: DetectorMeta) -> None: ...
        def update(self, chunk: DetectorInput) -> tuple[Tensor, Tensor]:  # (B, n), (B, n)

``update`` may add a third (B, n) bool series, the alarm state, when the detector decides
on its own scale and ``s_k > 1`` could differ from its decision by a rounding.  It never
sees the labels.  :class:`AlarmTracker`, on the scoring side, holds the onsets and
turns the series into the per-run :class:`~drinsgen.io.definitions.Verdicts` every detector
is scored by (alarms are the rising edges of ``s_k > 1``; the first one is the verdict, the
first at or after the onset the detection; scores are the maxima of s before and after the
onset) and the first passages over :data:`~drinsgen.io.definitions.PASSAGE_LEVELS` that the
operating characteristic (mean time between false alarms against delay) is drawn from.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch

from ..io.definitions import (PASSAGE_LEVELS, OperatingCurve, Verdicts, earliest, interval_index,
                              first_passages, interval_max)


@dataclass(frozen=True)
class DetectorMeta:
    """What a detector knows before the first chunk.

    Attributes
    ----------
    n_trajectories : int
        B, the trajectories of the batch.
    dt_s : float
        Time between consecutive inputs (s): the filter step in the generating pass, the
        stored interval over a stored dataset.
    sigma0 : (12,) float64
        Bias stability of each sensor (deg/h, µg): the no-fault spread of the estimates.
    steps_per_sample : int
        Filter steps per input sample (1 in the generating pass).
    sample_is_mean : bool
        Whether an input sample is the mean over its steps (``store.reduce=mean``) rather
        than the value at its last step.
    nominal : NominalModel, optional
        The navigation computer's model of the run (the generating pass gives it; a stored
        dataset does not): what a detector that propagates the filter's model needs.
    filter_settings : FilterSettings, optional
        The run's filter settings (P₀, Q's bias walk), with ``nominal``.
    """

    n_trajectories: int
    dt_s: float
    sigma0: np.ndarray
    steps_per_sample: int = 1
    sample_is_mean: bool = False
    nominal: object = None
    filter_settings: object = None


@dataclass
class DetectorInput:
    """One chunk of n steps of what a detector may use, for B trajectories (float64).

    Attributes
    ----------
    t_s : (n,) float64
        The steps' times (s).
    z : (B, n, 9) float64 or None
        The geometric-constraint observation, SI.
    filters : dict of str to dict
        Per filter variant (keyed by ``kf``/``stf``/``rnstf``, only the variants that ran):
        ``residual`` (B, n, 9) innovations γ (SI), ``innovation_var`` (B, n, 9) the
        diagonal of S, ``nis`` (B, n) γᵀS⁻¹γ, ``theta`` (B, n, 12) bias estimates (deg/h,
        µg), ``fading`` (B, n) λ, and ``d`` (B, n, 12) the Bayes diagnosis function where it
        was computed.
    phi : (n, 30, 30) float64 or None
        The nominal model's transition Φ_k (SI, joint-state order) of each step, shared by
        the batch (the generating pass only; None over a stored dataset).
    """

    t_s: torch.Tensor
    z: torch.Tensor | None
    filters: dict
    phi: torch.Tensor | None = None


class Detector(Protocol):
    """What every detector implements (see the module docstring).

    Attributes
    ----------
    name : str
        Its name in ``/detectors/<name>`` and on the leaderboard.
    isolates : bool
        Whether it names a sensor with its alarms (False: detection only, sensor −1).
    description : str
        One line: the method and its settings.
    """

    name: str
    isolates: bool
    description: str

    def reset(self, meta: DetectorMeta) -> None:
        """Start over for a batch of ``meta.n_trajectories`` runs.

        Parameters
        ----------
        meta : DetectorMeta
            B, the input step (s), σ_0 (12,) and how the inputs were stored.
        """

    def update(self, chunk: DetectorInput) -> tuple[torch.Tensor, torch.Tensor]:
        """Consume the next n steps.

        Parameters
        ----------
        chunk : DetectorInput
            The chunk's observations and filter outputs, (B, n, …).

        Returns
        -------
        statistic : (B, n) float64
            Normalised: the detector alarms where it exceeds 1.
        sensor : (B, n) int64
            The sensor it blames at each step (−1: none).
        alarm_state : (B, n) bool, optional
            A third element, its own decision where ``statistic > 1`` could differ from
            it by a rounding.
        """


def decision(result) -> tuple:
    """(statistic, sensor, alarm state or None) from a detector's answer to ``update``.

    Parameters
    ----------
    result : tuple
        What :meth:`Detector.update` returned: (statistic (B, n), sensor (B, n)) and
        optionally the alarm state (B, n).

    Returns
    -------
    statistic, sensor, alarm_state : the three series, the last None where not given.
    """
    return result[0], result[1], (result[2] if len(result) > 2 else None)


class AlarmTracker:
    """Verdicts and first passages of one detector from its (B, n) statistic and sensor series.

    Parameters
    ----------
    onset_s : (B,) float64
        Labelled onsets (NaN or +inf: fault-free).
    levels : (G,) float
        Levels of the normalised statistic for the operating curve.
    verdicts : bool, default True
        Whether to keep the verdicts too (False: the curve only, for a detector whose
        verdicts come from elsewhere, the Diagnoser's).
    grid_s : (T,) float, optional
        The stored sample times (s): with them the tracker also keeps the statistic's
        maximum over each stored interval (:func:`~drinsgen.io.definitions.interval_max`),
        which the scorer's time-matched windows and restart protocol read.
    """

    def __init__(self, onset_s: np.ndarray, levels=PASSAGE_LEVELS, verdicts: bool = True,
                 grid_s: np.ndarray | None = None):
        self.keep_verdicts = verdicts
        self.grid = None if grid_s is None else np.asarray(grid_s, np.float64)
        self.interval_max = None if grid_s is None else np.full((len(onset_s), len(self.grid)), np.nan)
        B = len(onset_s)
        self.onset = torch.as_tensor(np.nan_to_num(np.asarray(onset_s, np.float64), nan=np.inf))
        self.onset_np = self.onset.numpy()
        self.levels = np.asarray(levels, np.float64)
        self.state = torch.zeros(B, dtype=torch.bool)
        self.alarm = torch.zeros(B, dtype=torch.bool)
        self.sensor = torch.full((B,), -1, dtype=torch.long)
        self.time = torch.full((B,), float("nan"), dtype=torch.float64)
        self.p_alarm = torch.zeros(B, dtype=torch.bool)
        self.p_sensor = torch.full((B,), -1, dtype=torch.long)
        self.p_time = torch.full((B,), float("nan"), dtype=torch.float64)
        self.n_alarms = torch.zeros(B, dtype=torch.long)
        self.n_pre = torch.zeros(B, dtype=torch.long)
        self.score_pre = torch.zeros(B, dtype=torch.float64)
        self.score_post = torch.zeros(B, dtype=torch.float64)
        self.first_pre = np.full((B, len(self.levels)), np.nan)
        self.first_post = np.full((B, len(self.levels)), np.nan)

    def update(self, statistic: torch.Tensor, sensor: torch.Tensor, t_s: torch.Tensor,
               alarm_state: torch.Tensor | None = None) -> None:
        """Consume one chunk of a detector's answers.

        Parameters
        ----------
        statistic : (B, n) float
            Normalised statistic (alarm iff > 1); NaN counts as 0.
        sensor : (B, n) int, or None for a curve-only tracker
            Blamed sensor per step (−1: none).
        t_s : (n,) float64
            The steps' times (s).
        alarm_state : (B, n) bool, optional
            Overrides ``statistic > 1`` (equal to it but for rounding, when the detector
            decides on its own scale).
        """
        s = torch.nan_to_num(statistic.to(torch.float64).cpu(), nan=0.0)
        t = t_s.to(torch.float64).cpu()
        pre = t.view(1, -1) < self.onset.view(-1, 1)
        self._passages(s, t, pre)
        if self.grid is not None:
            # only the intervals the chunk reaches (t ascends); one may straddle two chunks:
            # the maximum of both parts
            k = interval_index(self.grid, t.numpy())
            lo, hi = int(k[0]), min(int(k[-1]), len(self.grid) - 1)
            if lo < len(self.grid):
                sub = slice(lo, hi + 1)
                self.interval_max[:, sub] = np.fmax(self.interval_max[:, sub],
                                                    interval_max(s.numpy(), t.numpy(), self.grid[sub]))
        if not self.keep_verdicts:
            return
        sensor = sensor.cpu().long()
        on = (s > 1.0) if alarm_state is None else alarm_state.cpu()
        rising = on & ~torch.cat([self.state.view(-1, 1), on[:, :-1]], 1)
        self.n_alarms += rising.sum(1)
        self.n_pre += (rising & pre).sum(1)
        self.state = on[:, -1].clone()
        self._latch(rising, sensor, t, self.alarm, self.sensor, self.time)
        self._latch(on & ~pre, sensor, t, self.p_alarm, self.p_sensor, self.p_time)
        zero = torch.zeros((), dtype=torch.float64)
        self.score_pre = torch.maximum(self.score_pre, torch.where(pre, s, zero).amax(1))
        self.score_post = torch.maximum(self.score_post, torch.where(~pre, s, zero).amax(1))

    def _passages(self, s: torch.Tensor, t: torch.Tensor, pre: torch.Tensor) -> None:
        """First passages of this chunk, for the runs whose chunk maximum before the onset,
        or after it, exceeds the lowest level not passed there yet (the levels passed are a
        prefix of the ascending levels: in most chunks a run passes none, nothing to search);
        ``pre`` (B, n) marks the steps before each run's onset."""
        s_np, G, pre = s.numpy(), len(self.levels), pre.numpy()
        rows = np.zeros(len(s_np), dtype=bool)
        for mask, first in ((pre, self.first_pre), (~pre, self.first_post)):
            passed = (~np.isnan(first)).sum(1)
            chunk_max = np.where(mask, s_np, -np.inf).max(1)
            rows |= (passed < G) & (chunk_max > self.levels[np.minimum(passed, G - 1)])
        rows = np.nonzero(rows)[0]
        if not len(rows):
            return
        a, b = first_passages(s[rows].numpy(), t.numpy(), self.onset_np[rows], self.levels)
        self.first_pre[rows] = earliest(self.first_pre[rows], a)
        self.first_post[rows] = earliest(self.first_post[rows], b)

    @staticmethod
    def _latch(events, sensor, t, flag, who, when):
        new = events.any(1) & ~flag
        if not bool(new.any()):
            return
        rows = torch.nonzero(new).squeeze(1)
        k = torch.argmax(events[rows].to(torch.int8), 1)
        who[rows] = sensor[rows, k]
        when[rows] = t[k]
        flag[rows] = True

    def verdicts(self) -> Verdicts:
        c = lambda x: x.numpy().copy()  # noqa: E731
        return Verdicts(c(self.alarm), c(self.sensor), c(self.time), c(self.p_alarm),
                        c(self.p_sensor), c(self.p_time), c(self.n_alarms), c(self.n_pre),
                        c(self.score_pre), c(self.score_post))

    def curve(self) -> OperatingCurve:
        return OperatingCurve(self.levels.copy(), self.first_pre.copy(), self.first_post.copy())

    def statistic_max(self) -> np.ndarray | None:
        """(B, T) the statistic's maximum per stored interval (None without ``grid_s``)."""
        return None if self.interval_max is None else self.interval_max.copy()


class LagBuffer:
    """x_{k−L} for every step k of consecutive chunks (zeros before the first sample).

    Parameters
    ----------
    lag : int
        L ≥ 1 steps.
    """

    def __init__(self, lag: int):
        self.lag = lag
        self.hist = None

    def lagged(self, x: torch.Tensor) -> torch.Tensor:
        """The chunk delayed by L steps: entry k is x_{k−L}, carried over from the previous
        chunks (zeros before the first sample).

        Parameters
        ----------
        x : (B, n, …)
            The next n steps; the same trailing shape from call to call.

        Returns
        -------
        (B, n, …): x_{k−L}.
        """
        if self.hist is None:
            self.hist = torch.zeros((x.shape[0], self.lag) + tuple(x.shape[2:]), dtype=x.dtype,
                                    device=x.device)
        cat = torch.cat([self.hist, x], 1)
        self.hist = cat[:, -self.lag:]
        return cat[:, :x.shape[1]]


__all__ = ["Detector", "DetectorMeta", "DetectorInput", "AlarmTracker", "LagBuffer", "decision"]
