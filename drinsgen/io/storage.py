"""HDF5 shard files: one writer per shard, streamed, chunked, atomic.

Layout (schema ``drinsgen/1``; documented in ``datasets/README.md``)::

    /                       attrs: schema, drinsgen_version, created, config (YAML), config_hash,
                            seed, shard, first_trajectory, n_trajectories, dt_s, duration_s,
                            every_s, z_every_s, reduce, detectors, sensors, units, fidelity,
                            filter_variant, backend, generation_seconds,
                            filter_variance_resets, complete
    /time_s                 (T,)        stored sample times, s since navigation start
    /labels/...             (B,)        fault_sensor, fault_time_s, fault_magnitude,
                                        fault_class, fault_kind (attrs: the kinds'
                                        units and parameters), trajectory_seed,
                                        trajectory_index
    /observations/z         (B, Tz, 9)  the navigation computer's observation (SI)
    /observations/time_s    (Tz,)       its times
    /observations/...       (Tz, …)     encoder_angles_deg (Tz, 2, 2), ship_position,
                                        ship_velocity_enu_mps, ship_rate_body_dps (Tz, 3)
    /residuals              (B, T, 9)   innovation γ_k (SI; attrs: components, units)
    /innovation/variance    (B, T, 9)   diagonal of the innovation covariance S_k (SI²)
    /innovation/nis         (B, T)      γ_kᵀ S_k⁻¹ γ_k
    /estimates/theta        (B, T, 12)  estimated biases (deg/h, µg)
    /diagnosis/d            (B, T, 12)  diagnosis function
    /diagnosis/fading       (B, T)      fading factor λ_k
    /verdicts/...           (B,)        alarm, sensor, time_s, post_onset_*, n_alarms, …
    /scores/pre, /scores/post (B, 12)   ROC scores (attrs: thresholds)
    /detectors/<name>/...   (B,), (B, G) every detector of the pass (:func:`write_detector`)
    /filter/normalisation   (9,)        Λ² used by the rnstf variant
    /truth/x                (B, T, 30)  optional true error states (SI)

The (B, T, …) series and ``/observations/z`` are samples at each interval's end or interval
means (``reduce``; :mod:`drinsgen.io.decimate`); the truth, the encoder angles and the ship's
motion are always the values at the interval's end.

The file is written as ``NAME.h5.partial`` and renamed to ``NAME.h5`` only after every
array and the ``complete`` flag are on disk, so a killed run never leaves a file that
looks complete.  The series' slices are assembled into HDF5 chunks, compressed and written
by one thread of the writer's own while the pipeline computes the next chunk
(:mod:`drinsgen.io.chunks`: the standard shuffle and deflate filters, applied by ISA-L);
the compression lets go of the GIL, so it runs beside the pipeline's single-threaded Python
instead of after it (docs/performance.md).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import queue
import threading
from dataclasses import dataclass
from typing import Optional

import h5py
import numpy as np
import yaml

from .. import __version__
from ..model.error_model import STATE_NAMES
from ..model.faults import KINDS, MAGNITUDE_UNITS
from ..model.observation import COMPONENTS, UNITS
from ..model.sensors import SENSOR_NAMES
from .chunks import ChunkedSeries
from .definitions import DetectorRecord, OperatingCurve, Verdicts

SCHEMA = "drinsgen/1"
UNITS_ATTR = {"theta": "deg/h (sensors 0-5), ug (sensors 6-11)", "time": "s",
              "fault_magnitude": "deg/h for gyros, ug for accelerometers",
              "residuals": "SI per component (rad, m/s, rad, m)", "truth": "SI"}


def shard_filename(shard: int) -> str:
    """File name of shard ``shard``: ``shard-NNNNN.h5``.

    Parameters
    ----------
    shard : int
        The shard's number (≥ 0), zero-padded to five digits.
    """
    return f"shard-{shard:05d}.h5"


def _chunks(shape, store):
    """Chunk shape along (B, T, …) within the 10 KiB-1 MiB band for float32."""
    b = min(shape[0], store.chunk_trajectories)
    if len(shape) == 1:
        return (max(1, shape[0]),)
    t = min(shape[1], store.chunk_samples)
    rest = int(np.prod(shape[2:])) if len(shape) > 2 else 1
    while b * t * rest * 4 > (1 << 20) and t > 16:
        t //= 2
    while b * t * rest * 4 < (10 << 10) and t < shape[1]:
        t = min(shape[1], t * 2)
    return (b, t) + tuple(shape[2:])


@dataclass(frozen=True)
class StoreSettings:
    """How a shard stores its series (``store`` in the config)."""

    #: stored-sample interval of the (B, T, …) series (residuals, estimates, d, …)
    every_s: float = 60.0
    #: interval of the observations /observations/z; None: the same as ``every_s``
    z_every_s: Optional[float] = None
    #: a stored sample is the value at the interval's end ("sample") or the mean over the
    #: interval's steps ("mean"); the true states are always samples
    reduce: str = "sample"
    #: the reduction of the observations; None: the same as ``reduce`` (``mean`` with a
    #: ``z_every_s`` of a few steps keeps their information at a fraction of the size)
    z_reduce: Optional[str] = None
    truth: bool = False
    #: HDF5's shuffle and deflate filters ("gzip"), or none; the bytes, never the values
    compression: str = "gzip"
    #: ISA-L's deflate level for the series (:data:`drinsgen.io.chunks.LEVELS`): 1 fastest,
    #: 3 smallest; the side arrays, written once, get HDF5's own zlib at the same number
    compression_level: int = 1
    chunk_trajectories: int = 64
    chunk_samples: int = 256

    @property
    def observations_reduce(self) -> str:
        """How a stored sample of the observations is reduced: ``z_reduce``, else ``reduce``."""
        return self.z_reduce or self.reduce


#: slices queued for the writing thread at most (each a chunk of the series, ≈ 1.7 MB for
#: 160 trajectories' observations at 1 s over a 300-step chunk): the pipeline waits beyond
#: it rather than holding a run's data in memory
WRITES_IN_FLIGHT = 4


class ShardWriter:
    """Streams one shard into ``PATH.partial`` and renames it to ``PATH`` on :meth:`finish`.

    The slices given to :meth:`write` are copied and written by a thread of the writer's
    own, in order; an error there is raised by the next :meth:`write`, :meth:`wait` or
    :meth:`finish`.

    Parameters
    ----------
    path : str
        The final shard path.
    run_config : RunConfig
        The run (storage settings, scenario, filter, shard and trajectory indices, B).
    labels : FaultLabels
        The (B,) fault labels.
    seeds : (B,) int
        Per-trajectory seeds.
    time_s : (T,) float
        Stored sample times (s since the start of navigation).
    normalisation : (9,) float
        Λ² used by the rnstf variant.
    z_time_s : (Tz,) float, optional
        Times of the stored observations (default ``time_s``).
    side : dict of (Tz, …) arrays, optional
        Per-time information shared by the trajectories (encoder angles, nominal motion),
        stored as given under its names.
    """

    def __init__(self, path: str, run_config, labels, seeds, time_s, normalisation,
                 z_time_s=None, side=None):
        self.path = path
        self.partial = path + ".partial"
        if os.path.exists(self.partial):
            os.remove(self.partial)
        store = run_config.store
        self.store = store
        B, T = run_config.n_trajectories, len(time_s)
        z_time_s = time_s if z_time_s is None else z_time_s
        Tz = len(z_time_s)
        series = {"observations/z": (B, Tz, 9), "residuals": (B, T, 9),
                  "innovation/variance": (B, T, 9), "innovation/nis": (B, T),
                  "estimates/theta": (B, T, 12), "diagnosis/d": (B, T, 12),
                  "diagnosis/fading": (B, T)}
        if store.truth:
            series["truth/x"] = (B, T, 30)
        self.f = h5py.File(self.partial, "w")
        f = self.f
        f.attrs.update({
            "schema": SCHEMA, "drinsgen_version": __version__,
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "config": yaml.safe_dump(run_config.resolved, sort_keys=False),
            "config_hash": run_config.data_hash(), "seed": run_config.scenario.seed,
            "shard": run_config.shard, "first_trajectory": run_config.indices.start,
            "n_trajectories": B, "dt_s": run_config.scenario.dt_s,
            "duration_s": run_config.scenario.duration_s, "every_s": store.every_s,
            "z_every_s": store.z_every_s if store.z_every_s is not None else store.every_s,
            "reduce": store.reduce, "z_reduce": store.observations_reduce,
            "detectors": list(run_config.detectors),
            "sensors": list(SENSOR_NAMES), "units": json.dumps(UNITS_ATTR),
            "fidelity": run_config.fidelity, "filter_variant": run_config.filter.variant,
            "backend": run_config.backend,
            "complete": False,
        })
        f.create_dataset("time_s", data=np.asarray(time_s, dtype=np.float64))
        f.create_dataset("observations/time_s", data=np.asarray(z_time_s, dtype=np.float64))
        for name, value in (side or {}).items():
            f.create_dataset(name, data=np.asarray(value, dtype=np.float32), **self._compression())
        lab = f.create_group("labels")
        lab.create_dataset("fault_sensor", data=labels.sensor.astype(np.int8))
        lab.create_dataset("fault_time_s", data=labels.onset_s.astype(np.float64))
        m = lab.create_dataset("fault_magnitude", data=labels.magnitude.astype(np.float64))
        m.attrs["units"] = UNITS_ATTR["fault_magnitude"]
        m.attrs["kind"] = labels.kind
        m.attrs["ramp_s"] = labels.ramp_s if (labels.kinds == "ramp").any() else 0.0
        lab.create_dataset("fault_class", data=labels.magnitude_class.astype(np.int8))
        k = lab.create_dataset("fault_kind", data=np.asarray(labels.kinds, dtype="S12"))
        k.attrs["kinds"] = ", ".join(KINDS)
        k.attrs["magnitude_units"] = json.dumps(MAGNITUDE_UNITS)
        for key, value in labels.parameters().items():
            k.attrs[key] = value
        lab.create_dataset("trajectory_seed", data=np.asarray(seeds, dtype=np.int64))
        lab.create_dataset("trajectory_index", data=np.asarray(run_config.indices, dtype=np.int64))
        fg = f.create_group("filter")
        fg.create_dataset("normalisation", data=np.asarray(normalisation, dtype=np.float64))
        fg.attrs["variant"] = run_config.filter.variant
        self.arrays = {}
        self.series = {}
        self._queue = queue.Queue(maxsize=WRITES_IN_FLIGHT)
        self._failure = None
        self._thread = None
        self._make("observations/z", series["observations/z"], components=list(COMPONENTS),
                   units=list(UNITS), reduce=store.observations_reduce)
        self._make("residuals", series["residuals"], components=list(COMPONENTS), units=list(UNITS))
        self._make("innovation/variance", series["innovation/variance"], components=list(COMPONENTS),
                   units=[f"({u})^2" for u in UNITS])
        self._make("innovation/nis", series["innovation/nis"],
                   definition="gamma^T S^-1 gamma, chi2(9) for a consistent filter")
        self._make("estimates/theta", series["estimates/theta"], components=list(SENSOR_NAMES),
                   units=UNITS_ATTR["theta"])
        self._make("diagnosis/d", series["diagnosis/d"], components=list(SENSOR_NAMES))
        self._make("diagnosis/fading", series["diagnosis/fading"])
        if store.truth:
            self._make("truth/x", series["truth/x"], components=list(STATE_NAMES), units="SI")

    def _compression(self) -> dict:
        if self.store.compression == "gzip":
            return dict(compression="gzip", compression_opts=self.store.compression_level, shuffle=True)
        return {}

    def _make(self, name, shape, **attrs):
        ds = self.f.create_dataset(name, shape=shape, dtype=np.float32,
                                   chunks=_chunks(shape, self.store) if shape[1] else None,
                                   **self._compression())
        ds.attrs.update(attrs)
        self.arrays[name] = ds
        if shape[1]:
            level = self.store.compression_level if self.store.compression == "gzip" else None
            self.series[name] = ChunkedSeries(ds, level)

    def write(self, b0: int, s0: int, **arrays):
        """Write rows ``b0:b0+b`` and stored samples ``s0:s0+s`` of each named array.

        Parameters
        ----------
        b0 : int
            First trajectory row.
        s0 : int
            First stored sample.
        **arrays : (b, s, …) array-like
            By dataset name (``residuals``, ``estimates/theta``, …); cast to float32. Every
            row of one batch, at some of its samples: a batch's samples in time order, and
            the batches one after another (:class:`drinsgen.io.chunks.ChunkedSeries`).
        """
        self._raise_failure()
        # copies: the caller may reuse its buffers while the thread writes
        slices = [(name, np.asarray(value).astype(np.float32)) for name, value in arrays.items()]
        if self._thread is None:
            self._thread = threading.Thread(target=self._write_queued, name="shard-writer", daemon=True)
            self._thread.start()
        self._queue.put((b0, s0, slices))

    def _write_queued(self):
        """The writing thread: every queued slice in order, until the ``None`` that ends it;
        after a failure the rest are taken and dropped, so that the caller never blocks."""
        while (item := self._queue.get()) is not None:
            if self._failure is not None:
                continue
            b0, s0, slices = item
            try:
                for name, v in slices:
                    self.series[name].write(b0, s0, v)
            except BaseException as ex:  # raised again in the caller's thread
                self._failure = ex

    def _raise_failure(self):
        if self._failure is not None:
            raise self._failure

    def wait(self):
        """Return once every slice given to :meth:`write` is in the file (the thread ends;
        a later :meth:`write` starts another), or raise what the writing failed with."""
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None
        self._raise_failure()

    def finish(self, verdicts, thresholds, extra_attrs=None, detectors=()):
        """Write the verdicts and scores, set ``complete`` and rename the file into place.

        Parameters
        ----------
        verdicts : Verdicts
            The (B,) verdicts and (B, 12) scores.
        thresholds : (12,) float
            The diagnosis thresholds.
        extra_attrs : dict, optional
            More root attributes.
        detectors : sequence of DetectorRecord
            Every detector run in the same pass, written under ``/detectors/<name>``.
        """
        self.wait()
        for name, series in self.series.items():
            if missing := series.incomplete():
                raise RuntimeError(f"{name}: chunks {missing[:4]} did not get every "
                                   "row and sample: the shard's batches did not write them all")
        f = self.f
        for record in detectors:
            write_detector(f, record)
        v = f.create_group("verdicts")
        v.create_dataset("alarm", data=verdicts.alarm.astype(bool))
        v.create_dataset("sensor", data=verdicts.sensor.astype(np.int8))
        v.create_dataset("time_s", data=verdicts.time_s.astype(np.float64))
        v.create_dataset("post_onset_alarm", data=verdicts.post_onset_alarm.astype(bool))
        v.create_dataset("post_onset_sensor", data=verdicts.post_onset_sensor.astype(np.int8))
        v.create_dataset("post_onset_time_s", data=verdicts.post_onset_time_s.astype(np.float64))
        v.create_dataset("n_alarms", data=verdicts.n_alarms.astype(np.int32))
        v.create_dataset("n_alarms_pre_onset", data=verdicts.n_alarms_pre_onset.astype(np.int32))
        s = f.create_group("scores")
        s.attrs["thresholds"] = np.asarray(thresholds, dtype=np.float64)
        s.attrs["definition"] = ("max over time of the min of d over the confirmation window; "
                                 "an alarm is confirmed at threshold h iff score > h")
        s.create_dataset("pre", data=verdicts.score_pre.astype(np.float64))
        s.create_dataset("post", data=verdicts.score_post.astype(np.float64))
        if extra_attrs:
            f.attrs.update(extra_attrs)
        f.attrs["complete"] = True
        f.flush()
        f.close()
        os.replace(self.partial, self.path)

    def abort(self):
        """Stop the writing thread, close the file and remove ``PATH.partial``."""
        try:
            if self._thread is not None:
                self._failure = self._failure or RuntimeError("aborted")  # drop what is queued
                self._queue.put(None)
                self._thread.join()
                self._thread = None
            self.f.close()
        finally:
            if os.path.exists(self.partial):
                os.remove(self.partial)


def write_detector(f: h5py.Group, record: DetectorRecord) -> None:
    """Write one detector's record under ``/detectors/<name>`` of an open file.

    Layout: ``alarm``, ``sensor``, ``time_s``, ``post_onset_alarm``, ``post_onset_sensor``,
    ``post_onset_time_s``, ``n_alarms``, ``n_alarms_pre_onset`` (B,), ``score_pre`` and
    ``score_post`` (B,) normalised (alarm iff > 1), and, with an operating curve,
    ``curve/levels`` (G,), ``curve/first_pre_s`` and ``curve/first_post_s`` (B, G); with
    the statistic's maxima per stored interval, ``statistic_max`` (B, T) float64 on
    ``/time_s``; attrs ``isolates``, ``description``.

    Parameters
    ----------
    f : h5py.Group
        The open file (or a group in it); ``detectors/<name>`` must not exist yet.
    record : DetectorRecord
        The detector's name, verdicts (B,), optional curve and interval maxima.
    """
    g = f.require_group("detectors").create_group(record.name)
    v = record.verdicts
    g.attrs.update(isolates=bool(record.isolates), description=record.description)
    for name, dtype in VERDICT_DTYPES.items():
        g.create_dataset(name, data=np.asarray(getattr(v, name)).astype(dtype))
    if record.curve is not None:
        c = g.create_group("curve")
        c.create_dataset("levels", data=np.asarray(record.curve.levels, dtype=np.float64))
        for name in ("first_pre_s", "first_post_s"):
            c.create_dataset(name, data=np.asarray(getattr(record.curve, name), dtype=np.float64),
                             compression="gzip", shuffle=True)
    if record.statistic_max is not None:
        # float64: a float32 copy could round a maximum just above the threshold onto it
        g.create_dataset("statistic_max", data=np.asarray(record.statistic_max, dtype=np.float64),
                         compression="gzip", shuffle=True)


def read_detector(g: h5py.Group) -> DetectorRecord:
    """The :class:`DetectorRecord` stored in group ``g`` (see :func:`write_detector`).

    Parameters
    ----------
    g : h5py.Group
        ``/detectors/<name>`` of an open shard; the record's name is the group's.

    Returns
    -------
    DetectorRecord: the verdicts as stored, the curve and ``statistic_max`` where present.
    """
    v = Verdicts(*(g[name][...] for name in VERDICT_DTYPES))
    curve = None
    if "curve" in g:
        c = g["curve"]
        curve = OperatingCurve(c["levels"][...], c["first_pre_s"][...], c["first_post_s"][...])
    series = g["statistic_max"][...] if "statistic_max" in g else None
    return DetectorRecord(g.name.rsplit("/", 1)[-1], v, curve, bool(g.attrs.get("isolates", True)),
                          str(g.attrs.get("description", "")), series)


#: the verdict arrays of a detector record and their stored types
VERDICT_DTYPES = {"alarm": bool, "sensor": np.int8, "time_s": np.float64,
                  "post_onset_alarm": bool, "post_onset_sensor": np.int8,
                  "post_onset_time_s": np.float64, "n_alarms": np.int32,
                  "n_alarms_pre_onset": np.int32, "score_pre": np.float64,
                  "score_post": np.float64}


def shard_status(path: str, config_hash: str) -> str:
    """'missing', 'complete' (same config) or 'foreign' (anything else in the way: a complete
    file of another config, an incomplete or unreadable file, another schema).

    Parameters
    ----------
    path : str
        The shard path.
    config_hash : str
        The hash of the configuration the caller would write.

    Returns
    -------
    str: one of ``"missing"``, ``"complete"``, ``"foreign"``.
    """
    if not os.path.exists(path):
        return "missing"
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("schema") != SCHEMA or not f.attrs.get("complete", False):
                return "foreign"
            return "complete" if f.attrs.get("config_hash") == config_hash else "foreign"
    except OSError:
        return "foreign"


__all__ = ["StoreSettings", "SCHEMA", "UNITS_ATTR", "shard_filename", "ShardWriter", "write_detector",
           "read_detector", "VERDICT_DTYPES", "shard_status"]
