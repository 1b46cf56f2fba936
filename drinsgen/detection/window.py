"""An off-the-shelf change detector: the sliding-window change-point score of the
``ruptures`` library (Truong, Oudre and Vayatis 2020, ``ruptures.Window`` with the least-
squares cost ``l2``) on the interval means of z, the baseline a non-specialist tries
(``drinsgen-detect detector=window``).

Why this one.  ``ruptures`` and ``river`` both install cleanly from wheels here; ruptures
needs only numpy and scipy (river pins numpy ≥ 2.2.5 and adds narwhals), its window score
is a public result (``Window.score``), so the statistic is continuous and the ROC and the
operating curve have something to sweep (river's Page-Hinkley and ADWIN expose only the
decision, ``drift_detected``, their statistic being private), and it works on z itself, the
observations any user has, with no filter.  A window on 60 s means of z is what issue 35's
user tried in 50 lines; its cost at the stored rate is ruptures' Python loop, three
variance evaluations of a window per bin and run: over the `paper` tier's ``train``
``full`` split (160 runs × 72 h, z at 1 s, 60 s bins) 86 s with reading z, fitting on its
40 fault-free runs 26 s, on the shared 2-core development machine (2026-12-22).

Statistic.  On x_j = Δm_j / c (:mod:`.observations`; c (9,) the spread of Δm over the
fault-free runs of the training split) and a window of w bins (``width_s``) ending at bin j,
ruptures' gain of a split in its middle is

    G_j = Σ_{i∈win} ‖x_i − x̄‖² − Σ_{i∈left} ‖x_i − x̄_left‖² − Σ_{i∈right} ‖x_i − x̄_right‖²
        = (w/4) ‖x̄_left − x̄_right‖²,

so for x white with unit variance G_j would be χ²(9) (mean 9).  The x here are not white:
Δm is the first difference of the bin means, so each half-window's mean telescopes to
(m_end − m_start)/(w/2) and for white z the gain's mean is only about 27/w; a step in Δm
(a bias step: z ramps) raises it by (w/4)‖step/c‖².  No distribution is assumed: G* is
set empirically (below).  G_j is known at the end of bin j (it uses bins j − w + 1 … j: causal),
held until the next bin, 0 before the first full window.  Normalised s_j = G_j / G*, where
G* is the lowest level whose rising edges on the training split's fault-free runs come at
most ``false_alarm_per_h`` per hour (:func:`~drinsgen.detection.observations.threshold_for_rate`).
Detection only (sensor −1).

The fitted c, G* and the storage they depend on go into a JSON model file;
:func:`load_window` refuses a dataset stored otherwise.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from dataclasses import asdict, dataclass

import numpy as np
import torch

from .. import __version__
from ..io.data import Dataset
from .base import DetectorInput, DetectorMeta
from .observations import (bin_samples, check_stored, dataset_changes, held, input_bins, stored_like,
                           threshold_for_rate, z_interval_s)
from .offline import OBSERVATION_AXIS

FORMAT = "drinsgen-window/1"


@dataclass(frozen=True)
class WindowSettings:
    """Settings of the window detector (``window`` in ``conf/detect.yaml``), fixed when it
    is fitted: ``bin_s`` (s) the interval of the means of z, ``width_s`` (s) the window
    (an even number of bins, at least 4), ``false_alarm_per_h`` the rate of its threshold
    on the training split's fault-free runs."""

    bin_s: float = 60.0
    width_s: float = 3600.0
    false_alarm_per_h: float = 0.01

    def width_bins(self) -> int:
        return 2 * (int(round(self.width_s / self.bin_s)) // 2)

    def validate(self, z_every_s: float) -> None:
        bin_samples(self.bin_s, z_every_s, "window.bin_s")
        w = self.width_s / self.bin_s
        if abs(w - round(w)) > 1e-6 or self.width_bins() < 4 or round(w) % 2:
            raise ValueError(f"window.width_s: {self.width_s:g}; allowed: an even number (>= 4) "
                             f"of window.bin_s ({self.bin_s:g} s)")
        if not self.false_alarm_per_h > 0:
            raise ValueError(f"window.false_alarm_per_h: {self.false_alarm_per_h}; allowed: > 0")


def window_gains(x: np.ndarray, width: int) -> np.ndarray:
    """G_j (the module docstring) of one run's x (J, 9) by ``ruptures.Window``: (J − w + 1,)
    float64, entry i for the window ending at bin i + w − 1."""
    import ruptures
    if len(x) < width:
        return np.zeros(0)
    # a last row no scored window reaches: ruptures scores the splits k in [w/2, n − w/2)
    signal = np.concatenate([x, np.zeros((1, x.shape[1]))]).astype(np.float64)
    algo = ruptures.Window(width=width, model="l2", min_size=1, jump=1).fit(signal)
    return np.asarray(algo.score, dtype=np.float64)


class WindowDetector:
    """The fitted window detector as a :class:`~drinsgen.detection.base.Detector` on z.

    Parameters
    ----------
    metadata : dict
        What :func:`fit_window` recorded: ``settings``, ``storage``, ``scale`` c (9,),
        ``decision`` (``threshold`` G*).
    """

    name = "window"
    isolates = False
    time_axis = OBSERVATION_AXIS

    def __init__(self, metadata: dict):
        self.metadata = metadata
        self.settings = WindowSettings(**metadata["settings"])
        self.scale = np.asarray(metadata["scale"], dtype=np.float64)
        self.threshold = float(metadata["decision"]["threshold"])
        tr = metadata["training"]
        self.description = (f"ruptures Window (l2) over {self.settings.width_s:g} s of the "
                            f"{self.settings.bin_s:g} s means of z; alarm at a gain over "
                            f"{self.threshold:.3g}, set at {self.settings.false_alarm_per_h:g} "
                            f"false alarms per hour on the fault-free runs of {tr['name']} "
                            f"({tr['config_hash']})")

    def reset(self, meta: DetectorMeta) -> None:
        B, w = meta.n_trajectories, self.settings.width_bins()
        self.bins = input_bins(self.metadata["storage"], self.settings.bin_s, meta.dt_s, "window")
        self.hist = np.zeros((B, w - 1, 9))
        self.n_bins = 0
        self.carried = torch.zeros(B, dtype=torch.float64)

    def update(self, chunk: DetectorInput):
        dm, last = self.bins.update(chunk.z)
        B, m, w = dm.shape[0], dm.shape[1], self.settings.width_bins()
        gains = np.zeros((B, m))
        if m:
            x = np.concatenate([self.hist, dm.numpy() / self.scale], 1)
            for b in range(B):  # ruptures fits one signal at a time
                gains[b] = window_gains(x[b], w)
            self.hist = x[:, m:]
            full = (self.n_bins + np.arange(m)) >= w - 1  # a window of real bins only
            gains[:, ~full] = 0.0
            self.n_bins += m
        statistic = torch.from_numpy(gains / self.threshold)
        s, self.carried = held(statistic, last, chunk.z.shape[1], self.carried)
        return s, torch.full(s.shape, -1, dtype=torch.long)


def run_gains(x: np.ndarray, width: int) -> np.ndarray:
    """G (R, J) of whole runs' x (R, J, 9): 0 before the first full window."""
    out = np.zeros(x.shape[:2])
    for r in range(len(x)):
        g = window_gains(x[r], width)
        out[r, width - 1:width - 1 + len(g)] = g
    return out


def fit_window_from_changes(dm: np.ndarray, t_end: np.ndarray, settings: WindowSettings) -> dict:
    """c and G* from the Δm (R, J, 9) of fault-free runs at bin end times t_end (J,) s:
    ``{"scale": c, "decision": {...}}`` (:func:`threshold_for_rate`'s fields)."""
    if not len(dm):
        raise ValueError("dataset: no fault-free runs to set the window detector's threshold "
                         "on; allowed: a training dataset with fault-free runs")
    scale = dm.reshape(-1, dm.shape[-1]).std(0).astype(np.float64) + 1e-6
    gains = run_gains(dm / scale, settings.width_bins())
    cut = threshold_for_rate(gains, t_end, np.full(len(dm), np.inf), settings.false_alarm_per_h)
    return {"scale": scale.tolist(), "decision": cut}


def fit_window(ds: Dataset, settings: WindowSettings = WindowSettings(), batch: int = 256) -> WindowDetector:
    """Fit the window detector's scale and threshold on the fault-free runs of ``ds``."""
    settings.validate(z_interval_s(ds))
    free = np.flatnonzero(ds.labels["fault_sensor"] < 0)
    if not len(free):
        raise ValueError(f"dataset: {ds.name} has no fault-free runs to set the window "
                         "detector's threshold on; allowed: a training dataset with fault-free runs")
    dm, t_end = dataset_changes(ds, settings.bin_s, batch, runs=free)
    fitted = fit_window_from_changes(dm, t_end, settings)
    return WindowDetector({
        "format": FORMAT, "settings": asdict(settings), "storage": stored_like(ds), **fitted,
        "training": {"name": ds.name, "config_hash": str(ds.attrs["config_hash"]),
                     "fault_free_runs": int(len(free))},
        "drinsgen_version": __version__,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")})


def save_window(path: str, det: WindowDetector) -> str:
    """Write the fitted detector's metadata to a JSON file (atomically)."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    tmp = f"{path}.{os.getpid()}.partial"
    with open(tmp, "w") as f:
        json.dump(det.metadata, f, indent=1)
    os.replace(tmp, path)
    return path


def load_window(path: str, ds: Dataset | None = None) -> WindowDetector:
    """The window detector saved in ``path``, checked against ``ds`` when given."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"model: {path}: no such file")
    try:
        with open(path) as f:
            meta = json.load(f)
    except (ValueError, UnicodeDecodeError) as e:
        raise ValueError(f"model: {path}: not a drinsgen window-detector file ({type(e).__name__})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValueError(f"model: {path}: not a drinsgen window-detector file (format {FORMAT})")
    if ds is not None:
        check_stored(meta["storage"], ds, f"model {path}")
    return WindowDetector(meta)


__all__ = ["WindowSettings", "WindowDetector", "window_gains", "run_gains", "fit_window",
           "fit_window_from_changes", "save_window", "load_window", "FORMAT"]
