"""Detectors over a stored dataset: the same :class:`~drinsgen.detection.base.Detector`
fed from the files instead of the generating pass.

A shard stores the outputs of one filter, its ``filter_variant`` (the innovations, the
diagonal of S, the NIS, the bias estimates, the fading factor and the Bayes diagnosis
function d), every ``every_s`` seconds, as samples or interval means (``reduce``).  So a
detector that reads only that filter's outputs can run offline: :func:`run_offline`
streams the series block by block (:meth:`drinsgen.io.data.Dataset.iter_chunks`), hands
them to the detector as :class:`DetectorInput` chunks with the stored interval as its
step (:class:`DetectorMeta` ``dt_s = every_s``, ``steps_per_sample = every_s / dt_s``,
``sample_is_mean`` from ``reduce``), and scores it with an :class:`AlarmTracker` per
block of trajectories, which alone holds the labelled onsets.  At ``every_s = dt_s`` the
record equals the one the pass stored (to the float32 rounding of the stored inputs:
``tests/detection/test_offline.py``); at a coarser interval it is the detector run at
that rate.

A detector that reads another filter variant, or an array the dataset does not store,
is refused before any work with one line that names what is missing.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from ..estimation.diagnosis import DiagnosisSettings
from ..io.data import Dataset
from ..io.definitions import PASSAGE_LEVELS, DetectorRecord, concatenate_records
from . import make_detector, variant_needed
from .base import AlarmTracker, DetectorInput, DetectorMeta, decision
from .settings import IN_PASS, Chi2Settings, CusumSettings, DetectionSettings

#: stored array → key of a filter's entry in :class:`DetectorInput`
FILTER_ARRAYS = {"residuals": "residual", "innovation/variance": "innovation_var",
                 "innovation/nis": "nis", "estimates/theta": "theta",
                 "diagnosis/fading": "fading", "diagnosis/d": "d"}


#: the time axis of a detector that reads only ``observations/z`` (its ``time_axis``)
OBSERVATION_AXIS = "observations/time_s"


class MissingInput(ValueError):
    """A detector asked for an input the stored dataset does not hold."""


class _StoredFilter(dict):
    """The stored outputs of one filter; a key the files lack is a one-line error."""

    def __init__(self, arrays: dict, variant: str, source: str):
        super().__init__(arrays)
        self.variant, self.source = variant, source

    def __missing__(self, key):
        stored = {v: k for k, v in FILTER_ARRAYS.items()}
        where = f" (/{stored[key]})" if key in stored else ""
        raise MissingInput(f"{key}{where}: the detector reads it, and {self.source} does not "
                           f"store it; stored for the {self.variant} filter: {', '.join(self)}")


class _StoredFilters(dict):
    def __init__(self, arrays: dict, variant: str, source: str):
        super().__init__({variant: _StoredFilter(arrays, variant, source)})
        self.variant, self.source = variant, source

    def __missing__(self, key):
        raise MissingInput(f"filter variant {key!r}: the detector reads its outputs, and "
                           f"{self.source} stores only the {self.variant} filter's "
                           f"(filter_variant); run it in the generating pass instead")


def stored_variant(ds: Dataset) -> str:
    """The filter variant whose outputs ``ds`` stores (root attr ``filter_variant``).

    Parameters
    ----------
    ds : Dataset
        The stored dataset.

    Returns
    -------
    str: a variant of :data:`~drinsgen.estimation.filter.VARIANTS`.
    """
    return str(ds.attrs["filter_variant"])


def offline_meta(ds: Dataset, n_trajectories: int, sigma0, axis: str = "time_s") -> DetectorMeta:
    """The :class:`DetectorMeta` of ``n_trajectories`` stored runs of ``ds``: one input per
    stored sample (of the filter's series, or of ``observations/z`` on its own axis).

    Parameters
    ----------
    ds : Dataset
        The stored dataset (root attrs ``dt_s``, ``every_s``, ``reduce``).
    n_trajectories : int
        B of the block.
    sigma0 : (12,) float
        Bias stability per sensor (deg/h, µg).
    axis : str
        ``"time_s"`` (the filter's series, every ``every_s``) or ``"observations/time_s"``
        (z, every ``z_every_s``).
    """
    from .observations import z_interval_s
    every = z_interval_s(ds) if axis == OBSERVATION_AXIS else float(ds.attrs["every_s"])
    dt = float(ds.attrs["dt_s"])
    return DetectorMeta(n_trajectories, every, np.asarray(sigma0, dtype=np.float64),
                        steps_per_sample=max(1, int(round(every / dt))),
                        sample_is_mean=str(ds.attrs.get("z_reduce", ds.attrs.get("reduce", "sample"))
                                           if axis == OBSERVATION_AXIS
                                           else ds.attrs.get("reduce", "sample")) == "mean")


def _with_overrides(cls, stored: dict, overrides: dict | None, prefix: str):
    fields = {f.name for f in dataclasses.fields(cls)}
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in (stored or {}).items()
              if k in fields}
    for k, v in (overrides or {}).items():
        if k not in fields:
            raise ValueError(f"{prefix}.{k}: unknown key; allowed: {', '.join(sorted(fields))}")
        if v is not None:
            values[k] = tuple(v) if isinstance(v, list) else v
    return cls(**values)


def dataset_settings(ds: Dataset, detection: dict | None = None,
                     diagnosis: dict | None = None) -> tuple[DetectionSettings, DiagnosisSettings]:
    """The detection and diagnosis settings the dataset was generated with (its stored
    config), with the non-None entries of ``detection`` (``{"chi2": {...}, "cusum": {...}}``)
    and ``diagnosis`` put over them; validated at the filter step ``dt_s``.

    Parameters
    ----------
    ds : Dataset
        The stored dataset (its ``config`` and root attr ``dt_s``).
    detection : dict, optional
        Overrides per detector, ``{"chi2": {...}, "cusum": {...}}`` (other keys refused).
    diagnosis : dict, optional
        Overrides of the diagnosis settings' fields.

    Returns
    -------
    (DetectionSettings, DiagnosisSettings)

    Raises
    ------
    ValueError
        An unknown key, naming it and the allowed ones, or a value the settings refuse.
    """
    cfg = ds.config
    det = cfg.get("detection") or {}
    over = detection or {}
    unknown = set(over) - {"chi2", "cusum"}
    if unknown:
        raise ValueError(f"detection.{sorted(unknown)[0]}: unknown key; allowed: chi2, cusum")
    settings = DetectionSettings(
        chi2=_with_overrides(Chi2Settings, det.get("chi2"), over.get("chi2"), "detection.chi2"),
        cusum=_with_overrides(CusumSettings, det.get("cusum"), over.get("cusum"), "detection.cusum"))
    diag = _with_overrides(DiagnosisSettings, cfg.get("diagnosis"), diagnosis, "diagnosis")
    # validated as the generating pass did, at the filter step; the detector built over
    # the stored interval checks its own settings against that (make_offline_detector)
    dt = float(ds.attrs["dt_s"])
    settings.chi2.validate(dt)
    settings.cusum.validate(dt)
    diag.validate(dt)
    return settings, diag


def make_offline_detector(name: str, ds: Dataset, detection: DetectionSettings,
                          diagnosis: DiagnosisSettings):
    """The built-in detector ``name`` (one of :data:`IN_PASS`) for ``ds``, refused with one
    line when it reads a filter variant that ``ds`` does not store (and ``glr``, which
    needs every filter step).

    Parameters
    ----------
    name : str
        One of :data:`IN_PASS` but ``glr``.
    ds : Dataset
        The stored dataset (``filter_variant``, ``every_s``).
    detection : DetectionSettings
        The detectors' settings, validated here at the stored interval ``every_s``.
    diagnosis : DiagnosisSettings
        The modified-Bayes test's settings.

    Returns
    -------
    Detector
    """
    if name not in IN_PASS:
        raise ValueError(f"detector: {name!r}; allowed: {', '.join(IN_PASS)}")
    if name == "glr":
        raise ValueError("detector: glr needs the filter's transition Φ and the kf filter's "
                         "innovations at every filter step, which a dataset does not store; "
                         "run it in the generating pass (detectors=[glr])")
    needed, have = variant_needed(name, detection), stored_variant(ds)
    if needed != have:
        hint = {"chi2": f"detection.chi2.variant={have}", "cusum": f"detection.cusum.variant={have}"}
        how = (f"set {hint[name]}, or run it in the generating pass" if name in hint
               else f"use {have}_bayes, or run it in the generating pass (detectors=[{name}])")
        raise ValueError(f"detector: {name} reads the {needed} filter's outputs and "
                         f"{ds.name} stores only the {have} filter's (filter_variant); {how}")
    every = float(ds.attrs["every_s"])
    try:
        if name == "chi2":
            detection.chi2.validate(every)
        elif name == "cusum":
            detection.cusum.validate(every)
    except ValueError as e:  # over the stored series the step is the stored interval
        raise ValueError(str(e).replace("sim.dt_s", "the stored interval every_s")) from None
    # the Bayes test's confirmation runs over whole stored samples; d comes stored
    return make_detector(name, detection, diagnosis)


def stored_inputs(ds: Dataset) -> list[str]:
    """The stored arrays a :class:`DetectorInput` is built from: the filter's outputs, and
    ``observations/z`` when it is on the series' time grid.

    Parameters
    ----------
    ds : Dataset
        The stored dataset (its first shard is read for the arrays present).

    Returns
    -------
    list of str: the arrays' paths in the shards.
    """
    names = list(FILTER_ARRAYS)
    if abs(float(ds.attrs.get("z_every_s", ds.attrs["every_s"])) - float(ds.attrs["every_s"])) < 1e-9:
        names.append("observations/z")
    import h5py
    with h5py.File(ds.paths[0], "r") as f:
        return [n for n in names if n in f]


def detector_inputs(ds: Dataset, batch: int = 256, samples: int | None = None, runs=None):
    """``(block, DetectorInput)`` per block of :meth:`Dataset.iter_chunks`: the stored
    filter's outputs as float64 tensors (``theta`` in deg/h and µg, as the pass gives it),
    ``z`` (SI) or None when the observations are stored on another grid.

    Parameters
    ----------
    ds : Dataset
        The stored dataset.
    batch : int
        Trajectories per block.
    samples : int, optional
        Stored samples per block (:meth:`Dataset.iter_chunks`' default when None).
    runs : slice or (R,) int, optional
        Global run positions to read, ascending; all of them when None.

    Yields
    ------
    (block, DetectorInput): the block read and its input, (b, s, …) tensors.
    """
    names = stored_inputs(ds)
    variant, source = stored_variant(ds), ds.name
    for block in ds.iter_chunks(names, batch=batch, samples=samples, runs=runs):
        t64 = lambda a: torch.from_numpy(np.asarray(a, dtype=np.float64))  # noqa: E731
        arrays = {FILTER_ARRAYS[n]: t64(block.arrays[n]) for n in names if n in FILTER_ARRAYS}
        z = t64(block.arrays["observations/z"]) if "observations/z" in block.arrays else None
        yield block, DetectorInput(t64(block.time_s), z, _StoredFilters(arrays, variant, source))


def observation_inputs(ds: Dataset, batch: int = 256, samples: int | None = None, runs=None):
    """``(block, DetectorInput)`` per block of ``observations/z`` on its own time axis
    (every ``z_every_s``): ``z`` (SI, float64) and no filter outputs, for a detector whose
    ``time_axis`` is :data:`OBSERVATION_AXIS`.

    Parameters
    ----------
    ds : Dataset
        The stored dataset.
    batch : int
        Trajectories per block.
    samples : int, optional
        Stored samples per block (:meth:`Dataset.iter_chunks`' default when None).
    runs : slice or (R,) int, optional
        Global run positions to read, ascending; all of them when None.

    Yields
    ------
    (block, DetectorInput): the block read and its input, z (b, s, 9).
    """
    source = ds.name
    for block in ds.iter_chunks(["observations/z"], batch=batch, samples=samples, runs=runs):
        z = torch.from_numpy(np.asarray(block.arrays["observations/z"], dtype=np.float64))
        t = torch.from_numpy(np.asarray(block.time_s, dtype=np.float64))
        yield block, DetectorInput(t, z, _StoredFilters({}, stored_variant(ds), source))


def run_offline(detector, ds: Dataset, sigma0=None, batch: int = 256, samples: int | None = None,
                levels=PASSAGE_LEVELS, runs=None) -> DetectorRecord:
    """Run ``detector`` over the stored series of ``ds`` and score it.

    Parameters
    ----------
    detector : Detector
        Any detector (``reset``/``update``); it is reset for every block of trajectories
        and fed that block's stored samples in order: of the filter's series, or of
        ``observations/z`` alone on its own axis where its ``time_axis`` is
        :data:`OBSERVATION_AXIS`.
    ds : Dataset
        The stored dataset.
    sigma0 : (12,) float, optional
        Bias stability (deg/h, µg) for :class:`DetectorMeta`; default the dataset's
        ``diagnosis.sigma0_*``.
    batch, samples : int
        Block size in trajectories and stored samples (memory, never the result).
    levels : (G,) float
        Levels of the operating curve.
    runs : slice or (R,) int, optional
        Ascending global run positions (default all).

    Returns
    -------
    DetectorRecord
        Verdicts (B,) and operating curve (B, G) over the runs, in run order.

    Raises ``ValueError`` (:class:`MissingInput`) when the detector reads a filter variant
    or an array that the dataset does not store.
    """
    if sigma0 is None:
        sigma0 = dataset_settings(ds)[1].sigma0
    onsets = ds.labels["fault_time_s"].astype(np.float64)
    grid_s = ds.time_s  # each stored sample is its own interval
    axis = getattr(detector, "time_axis", "time_s")
    inputs = observation_inputs if axis == OBSERVATION_AXIS else detector_inputs
    parts, tracker = [], None
    for block, chunk in inputs(ds, batch, samples, runs):
        if block.first:
            detector.reset(offline_meta(ds, len(block.runs), sigma0, axis))
            tracker = AlarmTracker(onsets[block.runs], levels, grid_s=grid_s)
        statistic, sensor, state = decision(detector.update(chunk))
        tracker.update(statistic, sensor, chunk.t_s, state)
        if block.last:
            parts.append(DetectorRecord(detector.name, tracker.verdicts(), tracker.curve(),
                                        detector.isolates, detector.description,
                                        tracker.statistic_max()))
    if not parts:
        raise ValueError(f"runs: none selected of the {ds.n_runs} runs of {ds.name}")
    record = concatenate_records(parts)
    every, reduce = float(ds.attrs["every_s"]), str(ds.attrs.get("reduce", "sample"))
    if axis == OBSERVATION_AXIS:
        from .observations import z_interval_s
        record.description = (f"{record.description}; run over the stored observations z "
                              f"(every {z_interval_s(ds):g} s, {reduce})")
    else:
        record.description = (f"{record.description}; run over the stored {stored_variant(ds)} "
                              f"series (every {every:g} s, {reduce})")
    return record


def write_predictions(path: str, ds: Dataset, record: DetectorRecord, attrs: dict | None = None) -> str:
    """Write one detector's record over ``ds`` to a predictions file (atomically).

    Layout: root attrs ``detector``, ``config_hash`` (the dataset's), ``dataset`` (its name),
    ``drinsgen_version``, ``isolates``, ``description``, ``every_s``, ``reduce``,
    ``filter_variant`` and ``attrs``; ``/trajectory_index`` (B,) the runs' global trajectory
    indices, in the record's order; ``/detectors/<name>`` the record
    (:func:`drinsgen.io.storage.write_detector`).

    Parameters
    ----------
    path : str
        The file to write (its folder is created; an existing file is replaced).
    ds : Dataset
        The dataset the record is over.
    record : DetectorRecord
        Over every run of ``ds``, in run order.
    attrs : dict, optional
        More root attributes (the learned detector's model file, …).
    """
    import os

    import h5py

    from .. import __version__
    from ..io.storage import write_detector
    if len(record.verdicts.alarm) != ds.n_runs:
        raise ValueError(f"record: {len(record.verdicts.alarm)} runs; {ds.name} has {ds.n_runs}")
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    tmp = f"{path}.{os.getpid()}.partial"
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs.update({"detector": record.name, "config_hash": str(ds.attrs["config_hash"]),
                            "dataset": ds.name, "drinsgen_version": __version__,
                            "isolates": bool(record.isolates), "description": record.description,
                            "every_s": float(ds.attrs["every_s"]),
                            "reduce": str(ds.attrs.get("reduce", "sample")),
                            "filter_variant": stored_variant(ds)})
            f.attrs.update(attrs or {})
            f.create_dataset("trajectory_index", data=ds.labels["trajectory_index"].astype(np.int64))
            write_detector(f, record)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


__all__ = ["run_offline", "write_predictions", "detector_inputs", "observation_inputs",
           "OBSERVATION_AXIS", "offline_meta", "dataset_settings",
           "make_offline_detector", "stored_variant", "stored_inputs",
           "MissingInput", "FILTER_ARRAYS"]
