"""A learned detector: a scikit-learn classifier fitted on the stored series of a training
dataset, applied to another through the same :class:`~drinsgen.detection.base.Detector`
interface (so :func:`~drinsgen.detection.offline.run_offline` scores it like the others).

Per stored sample k it sees causal features of the stored filter's outputs only:

* u_k = θ̂_k / σ_0 (12): the bias estimates in units of their bias stability;
* u_k − u_{k−L} (12): their change over the last ``lag_s`` (L samples);
* the mean NIS and the mean fading factor over the last ``window_s`` (2), the NIS as
  log(1 + mean) so that a linear model sees its bursts on a usable scale.

Target: the faulty sensor for samples at or after the labelled onset, "none" before it and
in fault-free runs (13 classes).  Samples before ``settle_s`` (the estimates converging
from their prior) are neither trained on nor alarmed at.  The classes are weighted so that
"none" and the faults weigh half each, the fault classes alike: without it the rare late
samples of one sensor would hardly count.

Its normalised statistic is s_k = (1 − P_k(none)) / ``threshold``, optionally confirmed by
the minimum over the last ``confirm_s``; it blames argmax_i P_k(sensor i).

A fitted model is saved with :mod:`joblib` as one file holding the estimator and its
metadata (the feature settings, the training dataset's name and config hash, the sklearn
and drinsgen versions).  :func:`load_learned` refuses to apply it to a dataset stored
otherwise (another ``every_s``, ``reduce``, ``dt_s`` or filter variant): its features would
mean something else there.  A model file is a pickle: load only files you trust.
"""

from __future__ import annotations

import datetime as _dt
import logging
import os
from dataclasses import asdict, dataclass

import numpy as np
import torch

from .. import __version__
from ..estimation.diagnosis import sliding_sum
from ..io.data import Dataset
from ..model.sensors import N_SENSORS
from .base import DetectorInput, DetectorMeta, LagBuffer
from .offline import dataset_settings, detector_inputs, stored_variant

log = logging.getLogger("drinsgen")

FORMAT = "drinsgen-learned/1"
CLASSIFIERS = ("logistic", "hgb")
#: the dataset attributes a model's features depend on: it applies only where they are equal
MATCHED_ATTRS = ("every_s", "reduce", "dt_s", "filter_variant")
FEATURE_NAMES = ([f"u_{i}" for i in range(N_SENSORS)] + [f"du_{i}" for i in range(N_SENSORS)]
                 + ["log1p_mean_nis", "mean_fading"])


@dataclass(frozen=True)
class LearnedSettings:
    """Settings of the learned detector (``learned`` in ``conf/detect.yaml``).

    ``classifier``, ``lag_s``, ``window_s``, ``settle_s``, ``max_rows`` and ``seed`` are
    fixed when it is fitted; ``threshold`` and ``confirm_s`` are its decision, stored with
    the model and open to change when it is applied."""

    classifier: str = "logistic"
    lag_s: float = 600.0
    window_s: float = 600.0
    settle_s: float = 1800.0
    threshold: float = 0.5
    confirm_s: float = 0.0
    max_rows: int = 500_000
    seed: int = 0

    def validate(self, every_s: float) -> None:
        if self.classifier not in CLASSIFIERS:
            raise ValueError(f"learned.classifier: {self.classifier!r}; allowed: {', '.join(CLASSIFIERS)}")
        for key in ("lag_s", "window_s"):
            if getattr(self, key) < every_s:
                raise ValueError(f"learned.{key}: {getattr(self, key)}; allowed: >= the stored "
                                 f"interval every_s ({every_s:g} s)")
        if self.settle_s < 0:
            raise ValueError(f"learned.settle_s: {self.settle_s}; allowed: >= 0")
        if not 0 < self.threshold < 1:
            raise ValueError(f"learned.threshold: {self.threshold}; allowed: > 0 and < 1")
        if self.confirm_s < 0:
            raise ValueError(f"learned.confirm_s: {self.confirm_s}; allowed: >= 0")
        if self.max_rows < 1:
            raise ValueError(f"learned.max_rows: {self.max_rows}; allowed: >= 1")


class Trailing:
    """Trailing means over the last W samples of consecutive chunks (fewer at the start).

    Parameters
    ----------
    window : int
        W ≥ 1 samples.
    """

    def __init__(self, window: int):
        self.window, self.hist, self.n_seen = window, None, 0

    def mean(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, n) → (B, n) with entry k the mean of x over samples max(0, k−W+1) … k."""
        W = self.window
        if self.hist is None:
            self.hist = torch.zeros(x.shape[0], W - 1, dtype=x.dtype)
        cat = torch.cat([self.hist, x], 1)
        sums = sliding_sum(cat, W)  # the same sums whatever the blocks (a cumsum's are not)
        count = torch.clamp(self.n_seen + torch.arange(1, x.shape[1] + 1), max=W)
        self.hist = cat[:, cat.shape[1] - (W - 1):]
        self.n_seen += x.shape[1]
        return sums / count.to(x.dtype)


class Features:
    """The causal features of consecutive chunks of one block of runs.

    Parameters
    ----------
    lag : int
        L, samples of the estimate change.
    window : int
        W, samples of the trailing means.
    sigma0 : (12,) float
        Bias stability (deg/h, µg).
    """

    def __init__(self, lag: int, window: int, sigma0):
        self.sigma0 = torch.as_tensor(np.asarray(sigma0, dtype=np.float64))
        self.lag = LagBuffer(lag)
        self.nis = Trailing(window)
        self.fading = Trailing(window)
        self.seen = None

    def update(self, f: dict) -> np.ndarray:
        """The stored filter's outputs of one chunk (``theta`` (B, n, 12) deg/h and µg,
        ``nis`` (B, n), ``fading`` (B, n)) → (B, n, F) float32 features."""
        u = f["theta"].to(torch.float64) / self.sigma0
        lagged = self.lag.lagged(u)
        if self.seen is None:  # before L samples there is no u_{k−L}: the change since the first
            self.seen = 0
            self.first = u[:, :1]
        n = u.shape[1]
        early = (self.seen + torch.arange(n)) < self.lag.lag
        lagged = torch.where(early.view(1, -1, 1), self.first, lagged)
        self.seen += n
        nis = torch.log1p(self.nis.mean(f["nis"].to(torch.float64)))
        fading = self.fading.mean(f["fading"].to(torch.float64))
        return torch.cat([u, u - lagged, nis.unsqueeze(-1), fading.unsqueeze(-1)], -1).numpy().astype(np.float32)


def _samples(seconds: float, every_s: float) -> int:
    return max(1, int(round(seconds / every_s)))


def _classifier(name: str, seed: int):
    if name == "hgb":
        from sklearn.ensemble import HistGradientBoostingClassifier
        return HistGradientBoostingClassifier(max_iter=100, learning_rate=0.1, max_leaf_nodes=31,
                                              early_stopping=False, random_state=seed)
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler
    return make_pipeline(StandardScaler(), LogisticRegression(max_iter=2000, C=1.0))


def class_weights(y: np.ndarray) -> np.ndarray:
    """Per-row weights: class 0 ("none") and the fault classes weigh half of the total each,
    every fault class present alike."""
    w = np.empty(len(y), dtype=np.float64)
    none = y == 0
    faults = np.unique(y[~none])
    n = len(y)
    if none.any():
        w[none] = 0.5 * n / none.sum()
    for c in faults:
        rows = y == c
        w[rows] = 0.5 * n / (len(faults) * rows.sum())
    return w


def training_rows(ds: Dataset, settings: LearnedSettings, sigma0, batch: int = 256):
    """Features (N, F) float32 and classes (N,) int (0 none, 1 + sensor) of the stored
    samples of ``ds`` at or after ``settle_s``: all of them, or a random ``max_rows`` of
    them (seeded by ``seed``), drawn block by block so that memory stays bounded."""
    every = float(ds.attrs["every_s"])
    lag, window = _samples(settings.lag_s, every), _samples(settings.window_s, every)
    labels = ds.labels
    sensor, onset = labels["fault_sensor"].astype(np.int64), labels["fault_time_s"].astype(np.float64)
    onset = np.where(sensor >= 0, np.nan_to_num(onset, nan=np.inf), np.inf)
    total = ds.n_runs * int((ds.time_s >= settings.settle_s).sum())
    # each row kept with the same probability: a uniform draw without holding every row,
    # drawn per (run, sample) from a generator of its own run, so that the rows kept do not
    # depend on how the runs are cut into blocks
    keep_p = min(1.0, 1.05 * settings.max_rows / max(1, total))
    T = len(ds.time_s)
    X, y, keys = [], [], []
    feats = None
    for block, chunk in detector_inputs(ds, batch=batch):
        if block.first:
            feats = Features(lag, window, sigma0)
        x = feats.update(chunk.filters[stored_variant(ds)])
        t = block.time_s
        settled = t >= settings.settle_s
        after = t[None, :] >= onset[block.runs][:, None]
        cls = np.where(after, sensor[block.runs][:, None] + 1, 0)
        key = block.runs[:, None].astype(np.int64) * T + (block.start + np.arange(len(t)))[None, :]
        x, cls, key = (x[:, settled].reshape(-1, x.shape[-1]), cls[:, settled].reshape(-1),
                       key[:, settled].reshape(-1))
        if keep_p < 1.0:
            u = np.stack([np.random.default_rng([settings.seed, int(r)]).random(T)
                          [block.start:block.start + len(t)][settled] for r in block.runs])
            kept = u.reshape(-1) < keep_p
            x, cls, key = x[kept], cls[kept], key[kept]
        X.append(x)
        y.append(cls)
        keys.append(key)
    order = np.argsort(np.concatenate(keys), kind="stable")  # run, then sample: block-free
    X, y = np.concatenate(X)[order], np.concatenate(y)[order]
    if len(y) > settings.max_rows:
        keep = np.sort(np.random.default_rng(settings.seed).choice(len(y), settings.max_rows,
                                                                  replace=False))
        X, y = X[keep], y[keep]
    return X, y


class LearnedDetector:
    """A fitted classifier as a :class:`~drinsgen.detection.base.Detector`.

    Parameters
    ----------
    model : sklearn estimator
        Fitted, with ``predict_proba`` and ``classes_`` ⊂ {0 (none), 1 … 12 (sensor + 1)}.
    metadata : dict
        What it was fitted with (:func:`fit_learned`): ``features`` (the matched dataset
        attributes, ``lag_s``, ``window_s``, ``settle_s``, ``sigma0``), ``decision``
        (``threshold``, ``confirm_s``), ``training`` and versions.
    """

    name = "learned"
    isolates = True

    def __init__(self, model, metadata: dict):
        self.model, self.metadata = model, metadata
        feats, dec = metadata["features"], metadata["decision"]
        self.variant = feats["filter_variant"]
        self.every_s = float(feats["every_s"])
        self.threshold, self.confirm_s = float(dec["threshold"]), float(dec["confirm_s"])
        classes = np.asarray(_final(model).classes_, dtype=np.int64)
        #: columns of predict_proba: which is "none", and the sensor of each fault column
        self.none_col = np.flatnonzero(classes == 0)
        self.fault_cols = np.flatnonzero(classes > 0)
        self.fault_sensor = classes[self.fault_cols] - 1
        tr = metadata.get("training", {})
        self.description = (f"{metadata['classifier']} classifier on the {self.variant} bias "
                            f"estimates, their {feats['lag_s']:g} s change and the "
                            f"{feats['window_s']:g} s mean NIS and fading (trained on "
                            f"{tr.get('name', '?')}, {tr.get('config_hash', '?')}); alarm at "
                            f"P(fault) > {self.threshold:g}"
                            + (f", confirmed over {self.confirm_s:g} s" if self.confirm_s else ""))

    def with_decision(self, threshold: float | None = None, confirm_s: float | None = None):
        """The same model with another threshold or confirmation time (None: keep)."""
        meta = {**self.metadata, "decision": {
            "threshold": self.threshold if threshold is None else float(threshold),
            "confirm_s": self.confirm_s if confirm_s is None else float(confirm_s)}}
        s = LearnedSettings(threshold=meta["decision"]["threshold"],
                            confirm_s=meta["decision"]["confirm_s"])
        s.validate(0.0)
        return LearnedDetector(self.model, meta)

    def reset(self, meta: DetectorMeta) -> None:
        if abs(meta.dt_s - self.every_s) > 1e-9:
            raise ValueError(f"learned: fitted on samples every {self.every_s:g} s; its input "
                             f"comes every {meta.dt_s:g} s")
        feats = self.metadata["features"]
        self.features = Features(_samples(feats["lag_s"], self.every_s),
                                 _samples(feats["window_s"], self.every_s), feats["sigma0"])
        self.settle_s = float(feats["settle_s"])
        self.C = _samples(self.confirm_s, self.every_s) + 1 if self.confirm_s > 0 else 1
        self.hist = torch.zeros(meta.n_trajectories, self.C - 1, dtype=torch.float64)
        self.n_seen = 0

    def update(self, chunk: DetectorInput):
        x = self.features.update(chunk.filters[self.variant])
        B, n, F = x.shape
        p = self.model.predict_proba(x.reshape(-1, F)).reshape(B, n, -1)
        p_none = p[..., self.none_col].sum(-1) if self.none_col.size else np.zeros((B, n))
        statistic = torch.from_numpy((1.0 - p_none) / self.threshold)
        statistic = statistic.masked_fill((chunk.t_s < self.settle_s).view(1, -1), 0.0)
        if self.fault_cols.size:
            sensor = torch.from_numpy(self.fault_sensor[np.argmax(p[..., self.fault_cols], -1)])
        else:
            sensor = torch.full((B, n), -1, dtype=torch.long)
        if self.C > 1:  # confirmation: the minimum over the last C samples (0 before C seen)
            cat = torch.cat([self.hist, statistic], 1)
            confirmed = cat.unfold(1, self.C, 1).amin(-1)
            early = (self.n_seen + torch.arange(n)) < self.C - 1
            statistic = confirmed.masked_fill(early.view(1, -1), 0.0)
            self.hist = cat[:, cat.shape[1] - (self.C - 1):]
        self.n_seen += n
        return statistic, sensor

    def save(self, path: str) -> str:
        """Write the model and its metadata to one joblib file (atomically)."""
        import joblib
        folder = os.path.dirname(os.path.abspath(path))
        os.makedirs(folder, exist_ok=True)
        tmp = f"{path}.{os.getpid()}.partial"
        joblib.dump({"format": FORMAT, "model": self.model, "metadata": self.metadata}, tmp)
        os.replace(tmp, path)
        return path


def _final(model):
    """The classifier at the end of a pipeline (or the model itself)."""
    return model.steps[-1][1] if hasattr(model, "steps") else model


def fit_learned(ds: Dataset, settings: LearnedSettings = LearnedSettings(), batch: int = 256,
                sigma0=None) -> LearnedDetector:
    """Fit the learned detector on the stored series of training dataset ``ds``.

    Parameters
    ----------
    ds : Dataset
        The training dataset (its labels are the targets).
    settings : LearnedSettings
        Classifier, feature windows, decision; at most ``max_rows`` samples are used (a
        random subset, seeded by ``seed``, when there are more; :func:`training_rows`).
    batch : int
        Trajectories read at once (memory only).
    sigma0 : (12,) float, optional
        Bias stability (deg/h, µg) of the feature scale; default the dataset's.

    Returns
    -------
    LearnedDetector, with its metadata; :meth:`LearnedDetector.save` writes it.

    Raises ``ValueError`` when the settings are invalid for the dataset or it has no
    faulty or no fault-free samples after ``settle_s``.
    """
    import sklearn
    every = float(ds.attrs["every_s"])
    settings.validate(every)
    if sigma0 is None:
        sigma0 = dataset_settings(ds)[1].sigma0
    X, y = training_rows(ds, settings, sigma0, batch)
    if not (y > 0).any() or not (y == 0).any():
        what = "faulty" if not (y > 0).any() else "fault-free"
        raise ValueError(f"dataset: {ds.name} has no {what} samples after learned.settle_s "
                         f"({settings.settle_s:g} s) to learn from; allowed: a training dataset "
                         "with faults (faults=demo or paper_mc) and fault-free stretches")
    model = _classifier(settings.classifier, settings.seed)
    w = class_weights(y)
    if hasattr(model, "steps"):
        model.fit(X, y, **{f"{model.steps[-1][0]}__sample_weight": w})
    else:
        model.fit(X, y, sample_weight=w)
    metadata = {
        "classifier": settings.classifier,
        "features": {**{k: _plain(ds.attrs[k]) for k in MATCHED_ATTRS}, "lag_s": settings.lag_s,
                     "window_s": settings.window_s, "settle_s": settings.settle_s,
                     "sigma0": [float(s) for s in sigma0], "names": FEATURE_NAMES},
        "decision": {"threshold": settings.threshold, "confirm_s": settings.confirm_s},
        "settings": asdict(settings),
        "training": {"name": ds.name, "config_hash": str(ds.attrs["config_hash"]),
                     "paths": list(ds.paths), "n_runs": ds.n_runs, "n_rows": int(len(y)),
                     "class_counts": {int(c): int((y == c).sum()) for c in np.unique(y)}},
        "sklearn_version": sklearn.__version__, "drinsgen_version": __version__,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    return LearnedDetector(model, metadata)


def _plain(value):
    return value.item() if isinstance(value, np.generic) else value


def check_dataset(metadata: dict, ds: Dataset, source: str = "model") -> None:
    """Refuse (one line) a dataset whose stored series differ from the training dataset's
    in what the features depend on (:data:`MATCHED_ATTRS`)."""
    feats = metadata["features"]
    differ = [k for k in MATCHED_ATTRS
              if (float(feats[k]) != float(ds.attrs[k]) if k in ("every_s", "dt_s")
                  else str(feats[k]) != str(ds.attrs[k]))]
    if differ:
        fitted = ", ".join(f"{k}={feats[k]}" for k in differ)
        here = ", ".join(f"{k}={_plain(ds.attrs[k])}" for k in differ)
        raise ValueError(f"{source}: fitted on series stored with {fitted}; dataset {ds.name} has "
                         f"{here}; fit a model on a dataset stored like this one")


def load_learned(path: str, ds: Dataset | None = None, threshold: float | None = None,
                 confirm_s: float | None = None) -> LearnedDetector:
    """A saved learned detector, checked against dataset ``ds`` (when given).

    Parameters
    ----------
    path : str
        The joblib file :meth:`LearnedDetector.save` wrote (a pickle: trusted files only).
    ds : Dataset, optional
        The dataset to apply it to: refused if stored otherwise than the training one.
    threshold, confirm_s : float, optional
        Another decision than the one it was saved with.

    Returns
    -------
    LearnedDetector.
    """
    import joblib
    import sklearn
    if not os.path.isfile(path):
        raise FileNotFoundError(f"model: {path}: no such file")
    try:
        blob = joblib.load(path)
    except Exception as e:  # a truncated or foreign file: say which
        raise ValueError(f"model: {path}: not a drinsgen learned-detector file ({type(e).__name__})") from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise ValueError(f"model: {path}: not a drinsgen learned-detector file (format {FORMAT})")
    meta = blob["metadata"]
    if meta.get("sklearn_version") != sklearn.__version__:
        log.warning("%s was fitted with scikit-learn %s; this is %s", path,
                    meta.get("sklearn_version"), sklearn.__version__)
    if ds is not None:
        check_dataset(meta, ds, f"model {path}")
    det = LearnedDetector(blob["model"], meta)
    if threshold is not None or confirm_s is not None:
        det = det.with_decision(threshold, confirm_s)
    return det


__all__ = ["LearnedDetector", "LearnedSettings", "fit_learned", "load_learned", "check_dataset",
           "training_rows", "class_weights", "Features", "Trailing", "CLASSIFIERS", "MATCHED_ATTRS",
           "FEATURE_NAMES"]
