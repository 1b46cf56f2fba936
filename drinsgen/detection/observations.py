"""What the detectors on the raw observations share: interval means of z in units of its
white-noise σ, their change from interval to interval, a statistic held between intervals,
and a threshold set at a false-alarm rate on runs whose labels are known.

z itself is far from white: it carries the difference of the two systems' navigation
errors (hundreds to thousands of σ over a run), which drifts slowly.  So both detectors
on z (:mod:`.sequence`, :mod:`.window`) start from

    m_j = (1/S) Σ_{k ∈ bin j} z_k / σ,        Δm_j = m_j − m_{j−1}  (Δm_0 = 0),     (9,)

over bins of S consecutive stored samples of z (``bin_s`` = S · the stored interval),
counted from the first sample.  A step of a gyro bias tilts the attitude differences at
a constant rate (a step in Δm of their components), a step of an accelerometer bias
drives the velocity differences (Schuler-modulated), so the change of the means is where
a fault shows, and the mean over S samples divides the white noise by √S.

Bin j is complete at its last sample; a detector's statistic at a sample of z is the one
of the last complete bin (:func:`held`), so it uses only the samples up to it.
"""

from __future__ import annotations

import numpy as np
import torch

from ..io.data import Dataset


def z_interval_s(ds: Dataset) -> float:
    """The interval of the stored ``/observations/z`` (s): ``z_every_s``, or ``every_s``
    where the shard left it null.

    Parameters
    ----------
    ds : Dataset
        The stored dataset (root attrs ``z_every_s``, ``every_s``).

    Returns
    -------
    float: the interval (s).
    """
    value = ds.attrs.get("z_every_s")
    if value is None or (isinstance(value, str) and value in ("", "None", "null")):
        value = ds.attrs["every_s"]
    return float(value)


def bin_samples(bin_s: float, every_s: float, key: str) -> int:
    """S = ``bin_s`` / ``every_s``, refused (naming ``key``) unless a whole number ≥ 1.

    Parameters
    ----------
    bin_s : float
        The bin (s).
    every_s : float
        The interval of the stored samples of z (s).
    key : str
        The setting ``bin_s`` came from, for the message.

    Returns
    -------
    int: S.
    """
    s = bin_s / every_s
    if not s >= 1 - 1e-9 or abs(s - round(s)) > 1e-6:
        raise ValueError(f"{key}: {bin_s:g}; allowed: a whole multiple of the stored interval of "
                         f"observations/z ({every_s:g} s)")
    return int(round(s))


class BinnedChanges:
    """Δm_j (the module docstring) of consecutive chunks of z, for one block of runs.

    Parameters
    ----------
    sigma : (9,) float
        White-noise σ of each component of z (SI), :attr:`Dataset.observation_sigma`.
    samples_per_bin : int
        S, stored samples of z per bin.
    """

    def __init__(self, sigma, samples_per_bin: int):
        self.sigma = torch.as_tensor(np.asarray(sigma, dtype=np.float64))
        self.S = int(samples_per_bin)
        self.partial = None   # (B, r, 9) the samples of the bin under way
        self.previous = None  # (B, 9) the mean of the last complete bin

    def update(self, z: torch.Tensor) -> tuple[torch.Tensor, np.ndarray]:
        """Consume the next n samples of z.

        Parameters
        ----------
        z : (B, n, 9) float
            The observations, SI.

        Returns
        -------
        dm : (B, m, 9) float64
            Δm of the m bins completed in this chunk, in σ.
        last : (m,) int
            Position in the chunk of each completed bin's last sample.
        """
        x = z.to(torch.float64) / self.sigma
        B = x.shape[0]
        done = 0 if self.partial is None else self.partial.shape[1]
        cat = x if self.partial is None else torch.cat([self.partial, x], 1)
        m = cat.shape[1] // self.S
        means = cat[:, :m * self.S].reshape(B, m, self.S, 9).mean(2)
        self.partial = cat[:, m * self.S:]
        first = means[:, :1] if self.previous is None else self.previous.unsqueeze(1)
        if m:
            dm = means - torch.cat([first, means[:, :-1]], 1)
            self.previous = means[:, -1]
        else:
            dm = means
        last = (np.arange(1, m + 1) * self.S - 1 - done).astype(np.int64)
        return dm, last


def held(values: torch.Tensor, last: np.ndarray, n: int, carried: torch.Tensor):
    """Each of n samples takes the value of the last bin complete at or before it.

    Parameters
    ----------
    values : (B, m, …)
        One value per bin completed in this chunk.
    last : (m,) int
        Position in the chunk of each bin's last sample (ascending).
    n : int
        Samples in the chunk.
    carried : (B, …)
        The value before the chunk's first complete bin (the previous chunk's last).

    Returns
    -------
    (B, n, …) the held values, and (B, …) the value to carry into the next chunk.
    """
    which = np.searchsorted(last, np.arange(n), side="right") - 1  # −1: none yet
    cat = torch.cat([carried.unsqueeze(1), values], 1)
    out = cat[:, torch.from_numpy(which + 1)]
    return out, cat[:, -1]


def dataset_changes(ds: Dataset, bin_s: float, batch: int = 256, runs=None):
    """Δm of every run of ``ds`` (or of ``runs``), over bins of ``bin_s`` from the first
    stored sample of z (the module docstring).

    Parameters
    ----------
    ds : Dataset
        The stored dataset (its ``observations/z`` and σ of z).
    bin_s : float
        The bin (s), a whole multiple of z's stored interval.
    batch : int
        Trajectories read at a time.
    runs : slice or (R,) int, optional
        Global run positions to read, ascending; all of them when None.

    Returns
    -------
    dm : (R, J, 9) float32
        Δm_j per run, in σ.
    t_s : (J,) float64
        The bins' end times (s): each bin's last sample of z.
    """
    every = z_interval_s(ds)
    S = bin_samples(bin_s, every, "bin_s")
    sigma = ds.observation_sigma
    t_z = ds.times("observations/z")
    J = len(t_z) // S
    out = []
    for block in ds.iter_chunks(["observations/z"], batch=batch, runs=runs):
        if block.first:
            bins, parts = BinnedChanges(sigma, S), []
        dm, _ = bins.update(torch.from_numpy(np.asarray(block.arrays["observations/z"])))
        parts.append(dm.numpy().astype(np.float32))
        if block.last:
            out.append(np.concatenate(parts, 1))
    if not out:
        raise ValueError(f"runs: none selected of the {ds.n_runs} runs of {ds.name}")
    return np.concatenate(out), t_z[np.arange(1, J + 1) * S - 1]


def stored_like(ds: Dataset) -> dict:
    """What a detector on z depends on in how ``ds`` was stored: z's interval (s) and
    reduction (``z_reduce``, or ``reduce`` in shards that have none), the filter step
    ``dt_s`` and σ of z (9,).

    Parameters
    ----------
    ds : Dataset
        The stored dataset.

    Returns
    -------
    dict: ``z_every_s`` (s), ``reduce``, ``dt_s`` (s) and ``observation_sigma`` (9 floats,
    SI), as a fitted detector records them.
    """
    reduce = ds.attrs.get("z_reduce", ds.attrs.get("reduce", "sample"))
    return {"z_every_s": z_interval_s(ds), "reduce": str(reduce), "dt_s": float(ds.attrs["dt_s"]),
            "observation_sigma": [float(v) for v in ds.observation_sigma]}


def step_means(stored: dict) -> bool:
    """Whether each stored z is the mean of its interval's filter steps (a mean, or a sample
    every step): then a bin of whole samples is the mean of the same steps whatever the
    interval, and the 60 s means of z at 1 s and of z as 10 s means agree.

    Parameters
    ----------
    stored : dict
        A :func:`stored_like` record.
    """
    return stored["reduce"] == "mean" or abs(stored["z_every_s"] - stored["dt_s"]) < 1e-9


def check_stored(fitted: dict, ds: Dataset, source: str) -> None:
    """Refuse (one line, naming each attribute) a dataset stored otherwise than the one a
    detector was fitted on (:func:`stored_like`): another filter step or σ of z, or z
    reduced otherwise, unless both store the means of the filter steps (:func:`step_means`;
    the bins must then still hold a whole number of samples, :func:`bin_samples`).

    Parameters
    ----------
    fitted : dict
        The fit's :func:`stored_like` record.
    ds : Dataset
        The dataset the detector is to run on.
    source : str
        The detector (or its file), for the message.

    Raises
    ------
    ValueError
        The storage differs, naming each attribute with both values.
    """
    here = stored_like(ds)
    differ = [k for k in ("dt_s", "observation_sigma")
              if not np.allclose(fitted[k], here[k], rtol=1e-9, atol=0)]
    same_z = (abs(fitted["z_every_s"] - here["z_every_s"]) < 1e-9 and fitted["reduce"] == here["reduce"])
    if not same_z and not (step_means(fitted) and step_means(here)):
        differ = [k for k in ("z_every_s", "reduce") if str(fitted[k]) != str(here[k])] + differ
    if differ:
        show = lambda d: ", ".join(f"{k}={d[k]}" for k in differ)  # noqa: E731
        raise ValueError(f"{source}: fitted on observations stored with {show(fitted)}; dataset "
                         f"{ds.name} has {show(here)}; fit it on a dataset stored like this one")


def input_bins(storage: dict, bin_s: float, input_every_s: float, name: str,
               fitted: str = "fitted") -> BinnedChanges:
    """The binning of a fitted detector's input (:class:`BinnedChanges`, ``bin_s`` bins of
    samples every ``input_every_s``), refused where the input's interval is not the fit's
    and the fitted z were not means of the filter steps (:func:`step_means`: only then do
    bins of another interval mean the same steps; the dataset's own storage is checked on
    loading, :func:`check_stored`).

    Parameters
    ----------
    storage : dict
        The fit's :func:`stored_like` record.
    bin_s : float
        The detector's bin (s), a whole multiple of ``input_every_s``.
    input_every_s : float
        The interval of the input's samples (s), ``DetectorMeta.dt_s``.
    name : str
        The detector, for the messages (``sequence``: ``sequence.bin_s``).
    fitted : str
        How the message says it was fitted (``trained``, ``fitted``).
    """
    every = float(storage["z_every_s"])
    if abs(input_every_s - every) > 1e-9 and not step_means(storage):
        raise ValueError(f"{name}: {fitted} on z every {every:g} s; its input comes every "
                         f"{input_every_s:g} s")
    return BinnedChanges(storage["observation_sigma"], bin_samples(bin_s, input_every_s, f"{name}.bin_s"))


def upcrossings(score: np.ndarray, valid: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """Per level h, the alarms of ``score > h`` (its rising edges, the first sample
    counting as one when over) among the ``valid`` samples, summed over the runs.

    Parameters
    ----------
    score : (R, T) float
        The statistic per run and sample.
    valid : (R, T) bool
        The samples that count (a prefix of each run: before its onset).
    levels : (G,) float
        The levels h.

    Returns
    -------
    (G,) int.
    """
    s = np.where(valid, score, -np.inf)
    counts = np.empty(len(levels), dtype=np.int64)
    step = max(1, int(2e7 // max(1, s.size)))  # bounded memory: (R, T) × step levels at a time
    for i in range(0, len(levels), step):
        h = levels[i:i + step].reshape(-1, 1, 1)
        on = s[None] > h
        rise = on[..., 1:] & ~on[..., :-1]
        counts[i:i + step] = on[..., 0].sum(1) + rise.sum((1, 2))
    return counts


def threshold_for_rate(score: np.ndarray, t_s: np.ndarray, end_s: np.ndarray,
                       false_alarm_per_h: float, n_levels: int = 512) -> dict:
    """The lowest level h at and above which ``score > h`` alarms at most ``false_alarm_per_h`` times
    per hour of the runs' stretches before ``end_s`` (the onset, or +inf fault-free).

    Alarms are counted as :class:`~drinsgen.detection.base.AlarmTracker` counts them (the
    rising edges of ``score > h``), per hour of the samples before ``end_s``: the restart
    protocol's false-alarm rate.  The levels tried are ``n_levels`` quantiles of the valid
    scores' upper tail and, above them all, a level no valid sample reaches.

    Parameters
    ----------
    score : (R, T) float
        The detector's raw statistic.
    t_s : (T,) float
        Its sample times (s); each sample stands for the interval to the previous one.
    end_s : (R,) float
        End of each run's fault-free stretch (s; +inf: the whole run).
    false_alarm_per_h : float
        The target rate (> 0).
    n_levels : int
        Candidate levels.

    Returns
    -------
    dict: ``threshold`` h, ``false_alarms`` (at h), ``hours`` (of fault-free stretches),
    ``false_alarm_per_h`` (the target).
    """
    if not false_alarm_per_h > 0:
        raise ValueError(f"false_alarm_per_h: {false_alarm_per_h}; allowed: > 0")
    t = np.asarray(t_s, dtype=np.float64)
    valid = t[None, :] < np.asarray(end_s, dtype=np.float64)[:, None]
    dt = np.diff(np.r_[0.0, t])
    hours = float((valid * dt[None, :]).sum() / 3600.0)
    if hours <= 0:
        raise ValueError("runs: no fault-free stretch to set the threshold on; allowed: a dataset "
                         "with fault-free runs or onsets after the start")
    x = np.asarray(score, dtype=np.float64)[valid]
    top = float(x.max())
    allowed = false_alarm_per_h * hours
    # the rate can only be met above the level that about `allowed` samples exceed
    q0 = max(0.0, 1.0 - 4.0 * (allowed + 1) / max(1, x.size))
    levels = np.unique(np.r_[np.quantile(x, np.linspace(q0, 1.0, n_levels)),
                             top + max(1e-6, abs(top) * 1e-6)])
    counts = upcrossings(np.asarray(score, dtype=np.float64), valid, levels)
    # the count of rising edges need not fall monotonically with h: the lowest level above
    # every level that breaks the rate (the top one breaks none)
    bad = np.flatnonzero(counts > allowed)
    i = int(bad[-1]) + 1 if bad.size else 0
    # halfway to the next score above it (the same alarms): a score recomputed with another
    # rounding (a detector streaming chunk by chunk) does not cross it where this one did not
    above = x[x > levels[i]]
    h = 0.5 * (levels[i] + above.min()) if above.size else float(levels[i])
    return {"threshold": float(h), "false_alarms": int(counts[i]), "hours": hours,
            "false_alarm_per_h": float(false_alarm_per_h)}


__all__ = ["BinnedChanges", "held", "dataset_changes", "z_interval_s", "bin_samples",
           "stored_like", "step_means", "check_stored", "input_bins",
           "upcrossings", "threshold_for_rate"]
