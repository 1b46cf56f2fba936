"""Predictions files: the verdicts of a detector run outside drinsgen, scored like the
built-in ones (``drinseval dataset=PATH predictions=FILE``).

One file per detector and dataset, HDF5 (``.h5``, ``.hdf5``), ``.npz`` or CSV; the schema
is documented in ``datasets/README.md`` (section "Predictions files").  In short, per
trajectory (B rows, any order, each of the dataset's ``/labels/trajectory_index`` once):

* ``trajectory_index`` (B,) int; ``alarm`` (B,) bool; ``sensor`` (B,) int, −1 … 11 (−1: the
  alarm names no sensor; CSV may give the name); ``time_s`` (B,) float, the declared time
  (s since navigation start) of the first alarm, NaN without one;
* ``config_hash`` of the dataset (HDF5 root attribute, npz 0-d array, CSV comment
  ``# config_hash: …``); ``detector`` (default: the file stem); ``isolates`` (default: whether
  any alarm names a sensor); ``description``;
* optional, every alarm: ``events/trajectory_index``, ``events/time_s``, ``events/sensor``
  (E,) (npz: ``events_…``; CSV: a section ``# events``), the first of each run agreeing with
  ``time_s`` / ``sensor``;
* optional, the statistic: ``score`` (B, T) on ``score_time_s`` (T,), alarm iff
  ``score > 1``, or iff ``score > threshold`` with a scalar ``threshold`` (CSV: a section
  ``# score`` whose header after ``trajectory_index`` holds the times).

Which field decides (``datasets/README.md``): the first-alarm protocol (correct diagnosis,
Table 2) is scored on ``alarm`` / ``time_s`` / ``sensor``; the restart protocol and the
time-matched windows on the score where one is given (its maximum over each stored
interval, alarm iff > threshold), else on the events (an alarm raised in the interval of
each), else on the first alarms alone.  A file whose fields contradict one another (an alarm
with its score never over the threshold, a score over it with no alarm or before the first
alarm, an event where the score is under it, a first event that is not ``time_s``) is
refused.  The scorer, not the detector, splits at the labelled onset: an alarm before it is
a false alarm, never a detection.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass

import h5py
import numpy as np

from drinsgen.io.data import DatasetError, open_dataset
from drinsgen.io.storage import read_detector
from drinsgen.io.definitions import (N_SENSORS, PASSAGE_LEVELS, SENSOR_NAMES, DetectorRecord,
                                     OperatingCurve, Verdicts, first_passages, interval_index,
                                     interval_max)

#: file extension → format
FORMATS = {".h5": "hdf5", ".hdf5": "hdf5", ".npz": "npz", ".csv": "csv"}
REQUIRED = ("trajectory_index", "alarm", "sensor", "time_s")
EVENTS = ("trajectory_index", "time_s", "sensor")
#: scalar metadata: HDF5 root attributes, npz 0-d arrays, CSV ``# key: value`` lines
META = ("config_hash", "detector", "isolates", "threshold", "description")


class PredictionsError(DatasetError):
    """A predictions file that cannot be scored: the message names the file and the field."""


@dataclass
class Predictions:
    """A predictions file, checked against its dataset and put in the dataset's run order.

    Attributes
    ----------
    record : DetectorRecord
        (B,) verdicts derived from the alarms (and events), normalised scores (NaN without a
        ``score``), the operating curve over :data:`PASSAGE_LEVELS` when a score is given.
    threshold : float
        The statistic's own threshold (1 if the score was given normalised), the scale of
        the scores in the metrics.
    path : str
        The file.
    """

    record: DetectorRecord
    threshold: float
    path: str


def _format(path: str) -> str:
    ext = os.path.splitext(path)[1].lower()
    if ext not in FORMATS:
        raise PredictionsError(f"{path}: unknown extension {ext or '(none)'!r}; allowed: "
                               f"{', '.join(FORMATS)}")
    return FORMATS[ext]


def _scalar(value):
    """A 0-d array, bytes or numpy scalar as a plain Python value."""
    value = np.asarray(value)
    if value.ndim:
        return value
    value = value.item()
    return value.decode() if isinstance(value, bytes) else value


# --- reading the three formats into one dict of raw fields ------------------------------

def _read_hdf5(path: str) -> dict:
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise PredictionsError(f"{path}: not a readable HDF5 file: {e}") from None
    raw = {}
    with f:
        for key in REQUIRED + ("score", "score_time_s") + tuple(f"events/{k}" for k in EVENTS) + META:
            if key in f and isinstance(f[key], h5py.Dataset):
                raw[key] = _scalar(f[key][()])
        for key in META:
            if key in f.attrs:
                raw[key] = _scalar(f.attrs[key])
    return raw


def _read_npz(path: str) -> dict:
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise PredictionsError(f"{path}: not a readable .npz file: {e}") from None
    raw = {}
    with z:
        for key in z.files:
            name = key[len("events_"):] if key.startswith("events_") else None
            try:
                value = _scalar(z[key])
            except ValueError as e:  # an object array
                raise PredictionsError(f"{path}: {key}: cannot be read without pickle ({e}); "
                                       "store numbers or strings") from None
            raw[f"events/{name}" if name in EVENTS else key] = value
    return raw


def _csv_sensor(text: str, path: str, line: int):
    t = text.strip()
    if t.lower() in ("", "none", "nan"):
        return -1
    if t in SENSOR_NAMES:
        return SENSOR_NAMES.index(t)
    try:
        return int(t)
    except ValueError:
        raise PredictionsError(f"{path}: sensor: {t!r} at line {line}; allowed: -1 … 11, a sensor "
                               f"name ({', '.join(SENSOR_NAMES)}) or empty") from None


def _csv_number(text: str, field: str, path: str, line: int, kind=float):
    t = text.strip()
    if kind is float and t.lower() in ("", "nan"):
        return math.nan
    try:
        return kind(t)
    except ValueError:
        what = "an integer" if kind is int else "a number (empty or nan: none)"
        raise PredictionsError(f"{path}: {field}: {t!r} at line {line}; must be {what}") from None


def _csv_bool(text: str, field: str, path: str, line: int) -> bool:
    t = text.strip().lower()
    if t in ("true", "1", "yes"):
        return True
    if t in ("false", "0", "no"):
        return False
    raise PredictionsError(f"{path}: {field}: {text.strip()!r} at line {line}; allowed: true, false, 1, 0")


def _read_csv(path: str) -> dict:
    try:
        with open(path, newline="") as f:
            lines = f.read().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise PredictionsError(f"{path}: not a readable CSV file: {e}") from None
    raw, sections, current = {}, {"runs": []}, "runs"
    for no, text in enumerate(lines, 1):
        if not text.strip():
            continue
        if text.startswith("#"):
            body = text[1:].strip()
            if body in ("events", "score"):
                current = body
                sections[current] = []
            elif ":" in body:
                key, value = (p.strip() for p in body.split(":", 1))
                if current == "runs" and not sections["runs"]:
                    raw[key] = value
                elif key in META:  # read nowhere else: refused rather than silently dropped
                    raise PredictionsError(f"{path}: {key}: '# {key}: …' at line {no}, after the table "
                                           "started; the '# key: value' lines go before the header")
            continue
        sections[current].append((no, next(csv.reader([text]))))
    for name, rows in sections.items():
        if not rows:
            if name == "runs":
                raise PredictionsError(f"{path}: no table; expected a header line "
                                       f"{','.join(REQUIRED)} and one row per trajectory")
            raise PredictionsError(f"{path}: section '# {name}' has no header line")
    header_no, header = sections["runs"][0]
    header = [h.strip() for h in header]
    for key in REQUIRED:
        if key not in header:
            raise PredictionsError(f"{path}: {key}: missing from the header (line {header_no}); "
                                   f"required columns: {', '.join(REQUIRED)}")
    col = {k: header.index(k) for k in REQUIRED}
    body = sections["runs"][1:]
    for no, row in body:
        if len(row) != len(header):
            raise PredictionsError(f"{path}: line {no}: {len(row)} fields, the header has {len(header)}")
    raw["trajectory_index"] = np.array([_csv_number(r[col["trajectory_index"]], "trajectory_index", path, no, int)
                                        for no, r in body], dtype=np.int64)
    raw["alarm"] = np.array([_csv_bool(r[col["alarm"]], "alarm", path, no) for no, r in body], dtype=bool)
    raw["sensor"] = np.array([_csv_sensor(r[col["sensor"]], path, no) for no, r in body], dtype=np.int64)
    raw["time_s"] = np.array([_csv_number(r[col["time_s"]], "time_s", path, no) for no, r in body], dtype=float)
    if "events" in sections:
        (hno, head), *rows = sections["events"]
        head = [h.strip() for h in head]
        for key in EVENTS:
            if key not in head:
                raise PredictionsError(f"{path}: events/{key}: missing from the '# events' header (line {hno}); "
                                       f"required: {', '.join(EVENTS)}")
        ix = {k: head.index(k) for k in EVENTS}
        raw["events/trajectory_index"] = np.array(
            [_csv_number(r[ix["trajectory_index"]], "events/trajectory_index", path, no, int) for no, r in rows],
            dtype=np.int64)
        raw["events/time_s"] = np.array([_csv_number(r[ix["time_s"]], "events/time_s", path, no)
                                         for no, r in rows], dtype=float)
        raw["events/sensor"] = np.array([_csv_sensor(r[ix["sensor"]], path, no) for no, r in rows], dtype=np.int64)
    if "score" in sections:
        (hno, head), *rows = sections["score"]
        if not head or head[0].strip() != "trajectory_index":
            raise PredictionsError(f"{path}: score: the '# score' header (line {hno}) must be "
                                   "trajectory_index, then the sample times in s")
        raw["score_time_s"] = np.array([_csv_number(h, "score_time_s", path, hno) for h in head[1:]], dtype=float)
        for no, r in rows:
            if len(r) != len(head):
                raise PredictionsError(f"{path}: score: line {no}: {len(r)} fields, the header has {len(head)}")
        order = np.array([_csv_number(r[0], "score", path, no, int) for no, r in rows], dtype=np.int64)
        score = np.array([[_csv_number(x, "score", path, no) for x in r[1:]] for no, r in rows],
                         dtype=float).reshape(len(rows), len(head) - 1)
        # the score rows are matched to the table's rows by trajectory_index
        where = {int(t): i for i, t in enumerate(raw["trajectory_index"])}
        if sorted(order.tolist()) != sorted(where) or len(set(order.tolist())) != len(order):
            raise PredictionsError(f"{path}: score: its trajectory_index column must list the table's "
                                   "trajectories, each once")
        aligned = np.empty_like(score)
        aligned[[where[int(t)] for t in order]] = score
        raw["score"] = aligned
    return raw


READERS = {"hdf5": _read_hdf5, "npz": _read_npz, "csv": _read_csv}


def read_raw(path: str) -> dict:
    """The fields of a predictions file as stored (no check against a dataset).

    Returns
    -------
    dict: field name (``trajectory_index``, ``events/time_s``, ``config_hash``, …) → array
    or scalar.  Raises :class:`PredictionsError` for an unknown extension or an unreadable
    file, ``FileNotFoundError`` for a missing one.
    """
    fmt = _format(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such predictions file")
    return READERS[fmt](path)


# --- checks ---------------------------------------------------------------------------

def _array(raw, key, path, ndim, kinds, what):
    if key not in raw:
        raise PredictionsError(f"{path}: {key}: missing; required: {', '.join(REQUIRED)}")
    a = np.asarray(raw[key])
    if a.ndim != ndim:
        raise PredictionsError(f"{path}: {key}: shape {a.shape}; expected {ndim} dimension(s)")
    if a.dtype.kind not in kinds:
        raise PredictionsError(f"{path}: {key}: dtype {a.dtype}; allowed: {what}")
    return a


def _sensors(raw, key, path, n):
    a = np.asarray(raw[key])
    if a.dtype.kind in "SUO":  # names, as CSV may give them (HDF5 strings read as objects)
        names = [s.decode() if isinstance(s, bytes) else str(s) for s in a.ravel()]
        bad = [s for s in names if s not in SENSOR_NAMES and s not in ("", "none")]
        if bad:
            raise PredictionsError(f"{path}: {key}: unknown sensor {bad[0]!r}; allowed: -1 … 11 or "
                                   f"{', '.join(SENSOR_NAMES)}")
        a = np.array([SENSOR_NAMES.index(s) if s in SENSOR_NAMES else -1 for s in names], dtype=np.int64)
    a = _array({key: a}, key, path, 1, "iu", "integer sensor indices -1 … 11")
    if a.shape != (n,):
        raise PredictionsError(f"{path}: {key}: shape {a.shape}; expected ({n},), one per row")
    return a.astype(np.int64)


def _times(a, key, path, duration_s, where, index, label="trajectory_index"):
    """Finite and within [0, duration] where ``where``."""
    bad = where & ~np.isfinite(a)
    if bad.any():
        need = "an alarm needs its declared time in s" if label == "trajectory_index" else "times must be finite"
        raise PredictionsError(f"{path}: {key}: NaN or infinite ({label} {index[bad][0]}); {need}")
    out = where & ((a < 0) | (a > duration_s))
    if out.any():
        raise PredictionsError(f"{path}: {key}: {a[out][0]:g} s ({label} {index[out][0]}) "
                               f"outside the run [0, {duration_s:g}] s")


def _range(s, key, path, index):
    bad = (s < -1) | (s >= N_SENSORS)
    if bad.any():
        raise PredictionsError(f"{path}: {key}: {s[bad][0]} (trajectory_index {index[bad][0]}) out of "
                               f"range; allowed: -1 (no sensor) … {N_SENSORS - 1}")


def load_predictions(path: str, ds, name: str | None = None) -> Predictions:
    """Read a predictions file, check it against ``ds`` and derive the detector's record.

    Parameters
    ----------
    path : str
        The file (``.h5``, ``.hdf5``, ``.npz`` or ``.csv``).
    ds : Dataset
        The dataset it was made for (its ``config_hash`` must match).
    name : str, optional
        The detector's name; default the file's ``detector`` field, else its stem.

    Returns
    -------
    Predictions, in the dataset's run order.  Raises :class:`PredictionsError` naming the
    file and the field for anything it cannot score.
    """
    if _format(path) == "hdf5" and _is_record_file(path):
        return _load_record_file(path, ds, name)
    raw = read_raw(path)
    want = str(ds.attrs["config_hash"])
    if "config_hash" not in raw:
        raise PredictionsError(f"{path}: config_hash: missing; required: the config_hash of the dataset "
                               f"it was made for ({want} here)")
    if str(raw["config_hash"]) != want:
        raise PredictionsError(f"{path}: config_hash {raw['config_hash']!r} is of another dataset; "
                               f"{ds.name}'s is {want!r}")
    index = _array(raw, "trajectory_index", path, 1, "iu", "integer")
    n = len(index)
    alarm = _array(raw, "alarm", path, 1, "biu", "bool (or 0/1)")
    if alarm.shape != (n,):
        raise PredictionsError(f"{path}: alarm: shape {alarm.shape}; expected ({n},), one per trajectory_index")
    if alarm.dtype.kind != "b" and not np.isin(alarm, (0, 1)).all():
        raise PredictionsError(f"{path}: alarm: values other than 0/1; allowed: bool, or 0/1")
    alarm = alarm.astype(bool)
    if "sensor" not in raw:
        raise PredictionsError(f"{path}: sensor: missing; required: {', '.join(REQUIRED)}")
    sensor = _sensors(raw, "sensor", path, n)
    time_s = _array(raw, "time_s", path, 1, "fiu", "float (s; NaN: no alarm)").astype(np.float64)
    if time_s.shape != (n,):
        raise PredictionsError(f"{path}: time_s: shape {time_s.shape}; expected ({n},), one per trajectory_index")

    ds_index = np.asarray(ds.labels["trajectory_index"], dtype=np.int64)
    uniq, counts = np.unique(index, return_counts=True)
    if (counts > 1).any():
        raise PredictionsError(f"{path}: trajectory_index: {uniq[counts > 1][0]} appears "
                               f"{counts[counts > 1][0]} times; each trajectory once")
    foreign = ~np.isin(index, ds_index)
    if foreign.any():
        raise PredictionsError(f"{path}: trajectory_index: {index[foreign][0]} is not in {ds.name} "
                               f"(its indices: {ds_index.min()} … {ds_index.max()})")
    missing = ~np.isin(ds_index, index)
    if missing.any():
        raise PredictionsError(f"{path}: trajectory_index: {int(missing.sum())} of the dataset's "
                               f"{len(ds_index)} trajectories missing (first: {ds_index[missing][0]})")
    duration_s = float(ds.attrs["duration_s"])
    _range(sensor, "sensor", path, index)
    _times(time_s, "time_s", path, duration_s, alarm, index)

    # into the dataset's order; runs without an alarm have no sensor and no time
    pos = _dataset_order(index, ds_index)
    alarm, sensor, time_s = alarm[pos], np.where(alarm, sensor, -1)[pos], np.where(alarm, time_s, np.nan)[pos]
    onset = np.nan_to_num(np.asarray(ds.labels["fault_time_s"], dtype=np.float64), nan=np.inf)
    B = len(ds_index)

    present = any(f"events/{k}" in raw for k in EVENTS)
    ev_pos, ev_time, ev_sensor, n_alarms = _alarm_events(raw, path, ds, ds_index, alarm, sensor, time_s)
    pre = ev_time < onset[ev_pos]
    n_pre = np.bincount(ev_pos[pre], minlength=B)
    post_alarm, post_sensor, post_time = np.zeros(B, bool), np.full(B, -1), np.full(B, np.nan)
    p = ev_pos[~pre]
    if len(p):  # the first alarm raised at or after the onset
        k = np.unique(p, return_index=True)[1]
        post_alarm[p[k]] = True
        post_sensor[p[k]], post_time[p[k]] = ev_sensor[~pre][k], ev_time[~pre][k]

    threshold = _threshold(raw, path)
    score_pre, score_post, curve, series = _score_series(raw, path, ds, pos, threshold, alarm, time_s,
                                                         ev_pos, ev_time, present, onset)
    isolates = _isolates(raw, path, bool((sensor[alarm] >= 0).any()))
    name = name or str(raw.get("detector") or os.path.splitext(os.path.basename(path))[0])
    v = Verdicts(alarm, sensor, time_s, post_alarm, post_sensor, post_time, n_alarms.astype(np.int64),
                 n_pre.astype(np.int64), score_pre, score_post)
    record = DetectorRecord(name, v, curve, isolates, str(raw.get("description", "")), series)
    return Predictions(record, threshold, path)


def _alarm_events(raw, path, ds, ds_index, alarm, sensor, time_s):
    """Every alarm of every run, in the dataset's run order: the file's event list where it
    has one (checked against its first alarms), else each alarming run's first alarm.

    Returns
    -------
    ev_pos, ev_time, ev_sensor : (E,) the run position, time (s) and sensor of each event,
        sorted by run then time
    n_alarms : (B,) the events of each run
    """
    B, duration_s = len(ds_index), float(ds.attrs["duration_s"])
    if any(f"events/{k}" in raw for k in EVENTS):
        for k in EVENTS:
            if f"events/{k}" not in raw:
                raise PredictionsError(f"{path}: events/{k}: missing; the event list needs "
                                       f"{', '.join('events/' + e for e in EVENTS)}")
        ev_index = _array(raw, "events/trajectory_index", path, 1, "iu", "integer")
        ev_time = _array(raw, "events/time_s", path, 1, "fiu", "float (s)").astype(np.float64)
        ev_sensor = _sensors(raw, "events/sensor", path, len(ev_index))
        if ev_time.shape != ev_index.shape:
            raise PredictionsError(f"{path}: events/time_s: shape {ev_time.shape}; expected "
                                   f"{ev_index.shape}, like events/trajectory_index")
        bad = ~np.isin(ev_index, ds_index)
        if bad.any():
            raise PredictionsError(f"{path}: events/trajectory_index: {ev_index[bad][0]} is not in {ds.name}")
        _range(ev_sensor, "events/sensor", path, ev_index)
        _times(ev_time, "events/time_s", path, duration_s, np.ones(len(ev_time), bool), ev_index)
        ev_pos = np.searchsorted(ds_index, ev_index) if (np.diff(ds_index) > 0).all() else \
            np.array([int(np.nonzero(ds_index == i)[0][0]) for i in ev_index], dtype=np.int64)
        order = np.lexsort((ev_time, ev_pos))
        ev_pos, ev_time, ev_sensor, ev_index = ev_pos[order], ev_time[order], ev_sensor[order], ev_index[order]
        n_alarms = np.bincount(ev_pos, minlength=B)
        first = np.unique(ev_pos, return_index=True)[1]
        has = np.zeros(B, bool)
        has[ev_pos[first]] = True
        if (has != alarm).any():
            b = int(np.nonzero(has != alarm)[0][0])
            raise PredictionsError(f"{path}: events: trajectory_index {ds_index[b]} has "
                                   f"{n_alarms[b]} events but alarm is {bool(alarm[b])}; a run alarms "
                                   "iff it has an event")
        f_time, f_sensor = np.full(B, np.nan), np.full(B, -1)
        f_time[ev_pos[first]], f_sensor[ev_pos[first]] = ev_time[first], ev_sensor[first]
        mismatch = alarm & ((f_time != time_s) | (f_sensor != sensor))
        if mismatch.any():
            b = int(np.nonzero(mismatch)[0][0])
            raise PredictionsError(f"{path}: events: the first event of trajectory_index {ds_index[b]} "
                                   f"({f_time[b]:g} s, sensor {f_sensor[b]}) is not its time_s/sensor "
                                   f"({time_s[b]:g} s, sensor {sensor[b]})")
    else:  # without a list, a file declares one alarm per alarming run: its first
        ev_pos = np.flatnonzero(alarm)
        ev_time, ev_sensor = time_s[ev_pos], sensor[ev_pos]
        n_alarms = alarm.astype(np.int64)
    return ev_pos, ev_time, ev_sensor, n_alarms


def _threshold(raw, path) -> float:
    """The file's ``threshold`` (its score alarms above it), 1 where it gives none."""
    threshold = 1.0
    if "threshold" in raw:
        try:
            threshold = float(raw["threshold"])
        except (TypeError, ValueError):
            threshold = math.nan
        if not (math.isfinite(threshold) and threshold > 0):
            raise PredictionsError(f"{path}: threshold: {raw['threshold']!r}; must be a positive number")
    return threshold


def _score_series(raw, path, ds, pos, threshold, alarm, time_s, ev_pos, ev_time, present, onset):
    """The normalised score's maxima before and from the onset, its first passages and its
    per-interval maxima on the dataset's grid; without a score, the alarms as a series.

    Returns
    -------
    score_pre, score_post : (B,) float64, NaN without a score (or a sample on that side)
    curve : OperatingCurve or None
    series : (B, T) float64, the per-interval maxima of s (alarms: 2 where one is raised)
    """
    ds_index = np.asarray(ds.labels["trajectory_index"], dtype=np.int64)
    B = n = len(pos)  # every run of the dataset, once (checked by the caller)
    duration_s = float(ds.attrs["duration_s"])
    grid = np.asarray(ds.time_s, dtype=np.float64)
    score_pre = score_post = np.full(B, np.nan)
    curve = None
    if "score" in raw:
        if "score_time_s" not in raw:
            raise PredictionsError(f"{path}: score_time_s: missing; a score (B, T) needs its (T,) sample times")
        t = _array(raw, "score_time_s", path, 1, "fiu", "float (s)").astype(np.float64)
        if not len(t):
            raise PredictionsError(f"{path}: score_time_s: no sample times; a score needs at least one "
                                   "(or leave score out)")
        score = _array(raw, "score", path, 2, "fiu", "float").astype(np.float64)
        if score.shape != (n, len(t)):
            raise PredictionsError(f"{path}: score: shape {score.shape}; expected ({n}, {len(t)}): one row per "
                                   "trajectory_index, one column per score_time_s")
        if not np.isfinite(t).all() or (np.diff(t) <= 0).any():
            raise PredictionsError(f"{path}: score_time_s: must be finite and strictly ascending")
        _times(t, "score_time_s", path, duration_s, np.ones(len(t), bool), np.arange(len(t)), "sample")
        if np.isinf(score).any():
            raise PredictionsError(f"{path}: score: infinite values; allowed: finite numbers, NaN where "
                                   "the statistic has no value")
        s = score[pos] / threshold
        _check_score_against_alarms(s, t, alarm, time_s, ds_index, path)
        if present:
            _check_events_against_score(s, t, ev_pos, ev_time, ds_index, path)
        pre_mask = t[None, :] < onset[:, None]
        # max before / from the onset; NaN where a run has no sample on that side
        with np.errstate(invalid="ignore"):
            low = np.where(np.isnan(s), -np.inf, s)
            score_pre = np.where(pre_mask, low, -np.inf).max(1)
            score_post = np.where(~pre_mask, low, -np.inf).max(1)
        score_pre[np.isneginf(score_pre)] = np.nan
        score_post[np.isneginf(score_post)] = np.nan
        first_pre, first_post = first_passages(s, t, onset, PASSAGE_LEVELS)
        curve = OperatingCurve(PASSAGE_LEVELS.copy(), first_pre, first_post)
        series = interval_max(s, t, grid)
    else:
        # no statistic: the alarms themselves, 2 (over the threshold 1) in every interval
        # that holds one, 0 elsewhere
        series = np.zeros((B, len(grid)))
        k = interval_index(grid, ev_time)
        inside = k < len(grid)
        series[ev_pos[inside], k[inside]] = 2.0

    return score_pre, score_post, curve, series


def _isolates(raw, path, default: bool) -> bool:
    """The file's ``isolates`` flag (true/false, 1/0), else ``default``."""
    isolates = default
    if "isolates" in raw:
        value = raw["isolates"]
        if isinstance(value, str):
            if value.strip().lower() not in ("true", "false", "1", "0"):
                raise PredictionsError(f"{path}: isolates: {value!r}; allowed: true, false")
            value = value.strip().lower() in ("true", "1")
        else:
            v = np.asarray(value)
            if v.shape != () or v.dtype.kind not in "biu" or (v.dtype.kind != "b" and int(v) not in (0, 1)):
                raise PredictionsError(f"{path}: isolates: {v.tolist()!r}; allowed: true, false (or 1, 0)")
        isolates = bool(value)
    return isolates


def _check_score_against_alarms(s, t, alarm, time_s, ds_index, path) -> None:
    """Refuse a file whose score contradicts its alarms (alarm iff score > threshold): a run
    with its score over the threshold but no alarm, an alarm with the score never over it,
    or a first alarm later than the first sample over it (the score raised one earlier)."""
    over = np.nan_to_num(s, nan=-np.inf) > 1.0
    any_over = over.any(1)
    first_over = np.where(any_over, t[np.argmax(over, 1)], np.nan)
    for bad, why in ((any_over & ~alarm, "its score exceeds the threshold but alarm is false"),
                     (alarm & ~any_over, "alarm is true but its score never exceeds the threshold"),
                     (alarm & any_over & (first_over < time_s),
                      "its score exceeds the threshold before its first alarm's time_s")):
        if bad.any():
            b = int(np.flatnonzero(bad)[0])
            raise PredictionsError(f"{path}: score: trajectory_index {ds_index[b]}: {why} (alarm iff "
                                   "score > threshold: the score, alarm and time_s must agree)")



def _check_events_against_score(s, t, ev_pos, ev_time, ds_index, path) -> None:
    """Refuse events where the score says there is no alarm: the first score sample at or
    after each event must be over the threshold (the score decides the restart protocol and
    the windows, so it must show every alarm the events declare)."""
    k = interval_index(t, ev_time)  # the first sample at or after each event
    inside = k < len(t)
    over = np.ones(len(ev_time), bool)
    over[inside] = np.nan_to_num(s[ev_pos[inside], k[inside]], nan=-np.inf) > 1.0
    if not over.all():
        e = int(np.flatnonzero(~over)[0])
        raise PredictionsError(f"{path}: events: trajectory_index {ds_index[ev_pos[e]]}: an event at "
                               f"{ev_time[e]:g} s where the score is not over the threshold (at "
                               f"{t[k[e]]:g} s, the first sample after it); alarm iff score > threshold")


def _dataset_order(index: np.ndarray, ds_index: np.ndarray) -> np.ndarray:
    """Positions in a file's rows (trajectory indices ``index``, the same set as the
    dataset's) of the dataset's runs ``ds_index``, in the dataset's order."""
    return np.argsort(index)[np.searchsorted(np.sort(index), ds_index)]


def _is_record_file(path: str) -> bool:
    """Whether ``path`` is a record file of ``drinsgen-detect`` (a ``/detectors/<name>`` group
    beside ``trajectory_index``) rather than a user's predictions file."""
    try:
        with h5py.File(path, "r") as f:
            return "detectors" in f and "alarm" not in f
    except OSError:
        return False


def _load_record_file(path: str, ds, name: str | None) -> Predictions:
    """A ``drinsgen-detect`` record file: the full record its tracker formed over ``ds``
    (verdicts, normalised scores, operating curve), checked and put in the dataset's order."""
    with h5py.File(path, "r") as f:
        names = list(f["detectors"])
        if len(names) != 1:
            raise PredictionsError(f"{path}: detectors: {len(names)} records; a record file holds one")
        want, got = str(ds.attrs["config_hash"]), _scalar(f.attrs.get("config_hash", ""))
        if str(got) != want:
            raise PredictionsError(f"{path}: config_hash {got!r} is of another dataset; "
                                   f"{ds.name}'s is {want!r}")
        if "trajectory_index" not in f:
            raise PredictionsError(f"{path}: trajectory_index: missing")
        index = f["trajectory_index"][...].astype(np.int64)
        record = read_detector(f[f"detectors/{names[0]}"])
        attr_name = str(_scalar(f.attrs["detector"])) if "detector" in f.attrs else None
    ds_index = np.asarray(ds.labels["trajectory_index"], dtype=np.int64)
    if len(index) != len(ds_index) or set(index.tolist()) != set(ds_index.tolist()):
        raise PredictionsError(f"{path}: trajectory_index: not the {len(ds_index)} trajectories of {ds.name}")
    pos = _dataset_order(index, ds_index)
    v = Verdicts(*(np.asarray(getattr(record.verdicts, k))[pos] for k in Verdicts.__dataclass_fields__))
    curve = record.curve
    if curve is not None:
        curve = OperatingCurve(curve.levels, curve.first_pre_s[pos], curve.first_post_s[pos])
    series = None if record.statistic_max is None else record.statistic_max[pos]
    return Predictions(DetectorRecord(name or attr_name or record.name, v, curve, record.isolates,
                                      record.description, series), 1.0, path)


# --- writing ---------------------------------------------------------------------------

def write_predictions(path: str, dataset, alarm, sensor, time_s, *, score=None, score_time_s=None,
                      events=None, detector: str | None = None, threshold: float | None = None,
                      isolates: bool | None = None, description: str = "") -> str:
    """Write a predictions file for ``dataset``, filling in its trajectory indices and config hash.

    Parameters
    ----------
    path : str
        The file; its extension picks the format (``.h5``, ``.hdf5``, ``.npz``, ``.csv``).
    dataset : Dataset or str
        The dataset the detector ran on (or its path), rows in its run order.
    alarm : (B,) bool
        The run alarmed.
    sensor : (B,) int
        Sensor index named by the first alarm, −1 none (a detector that does not isolate).
    time_s : (B,) float
        Declared time (s since navigation start) of the first alarm, NaN without one.
    score : (B, T) float, optional
        The detector's statistic, alarm iff ``score > 1`` (or ``> threshold``).
    score_time_s : (T,) float, optional
        Sample times of ``score`` (s), ascending; required with ``score``.
    events : dict or tuple, optional
        Every alarm: ``{"trajectory_index": (E,), "time_s": (E,), "sensor": (E,)}`` or a tuple
        in that order; the first event of a run is its ``time_s`` / ``sensor``.
    detector : str, optional
        Its name in the leaderboard (default: the file stem).
    threshold : float, optional
        The statistic's own threshold, when ``score`` is not normalised.
    isolates : bool, optional
        Whether the detector names sensors (default: whether any alarm does).
    description : str
        One line for the report.

    Returns
    -------
    str: ``path``.
    """
    fmt = _format(path)
    ds = open_dataset(dataset) if isinstance(dataset, str) else dataset
    index = np.asarray(ds.labels["trajectory_index"], dtype=np.int64)
    B = len(index)
    fields = {"trajectory_index": index, "alarm": np.asarray(alarm, dtype=bool),
              "sensor": np.asarray(sensor, dtype=np.int64), "time_s": np.asarray(time_s, dtype=np.float64)}
    for key, a in fields.items():
        if a.shape != (B,):
            raise ValueError(f"{key}: shape {a.shape}; expected ({B},), one per run of {ds.name}")
    if (score is None) != (score_time_s is None):
        raise ValueError("score, score_time_s: give both or neither")
    if score is not None:
        fields["score"] = np.asarray(score, dtype=np.float64)
        fields["score_time_s"] = np.asarray(score_time_s, dtype=np.float64)
    if events is not None:
        ev = [events[k] for k in EVENTS] if isinstance(events, dict) else list(events)
        fields.update({f"events/{k}": np.asarray(v, dtype=np.float64 if k == "time_s" else np.int64)
                       for k, v in zip(EVENTS, ev)})
    meta = {"config_hash": str(ds.attrs["config_hash"]), "description": description}
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    if detector is not None:
        meta["detector"] = detector
    if threshold is not None:
        meta["threshold"] = float(threshold)
    if isolates is not None:
        meta["isolates"] = bool(isolates)
    if fmt == "hdf5":
        with h5py.File(path, "w") as f:
            for key, a in fields.items():
                f.create_dataset(key, data=a)
            f.attrs.update(meta)
    elif fmt == "npz":
        np.savez(path, **{k.replace("/", "_"): a for k, a in fields.items()},
                 **{k: np.array(v) for k, v in meta.items()})
    else:
        _write_csv(path, fields, meta)
    return path


def _sensor_cell(s: int) -> str:
    """A sensor as CSV writes it: its name, empty for −1 (anything else as is, to be refused)."""
    return SENSOR_NAMES[s] if 0 <= s < N_SENSORS else "" if s == -1 else str(s)


def _cell(x) -> str:
    return "" if isinstance(x, float) and math.isnan(x) else repr(float(x)) if isinstance(x, float) else str(x)


def _write_csv(path: str, fields: dict, meta: dict) -> None:
    with open(path, "w", newline="") as f:
        for key, value in meta.items():
            if str(value):
                f.write(f"# {key}: {str(value).lower() if isinstance(value, bool) else value}\n")
        w = csv.writer(f, lineterminator="\n")
        w.writerow(REQUIRED)
        for i, a, s, t in zip(*(fields[k] for k in REQUIRED)):
            w.writerow([int(i), "true" if a else "false", _sensor_cell(s), _cell(float(t))])
        if "events/time_s" in fields:
            f.write("# events\n")
            w.writerow(EVENTS)
            for i, t, s in zip(*(fields[f"events/{k}"] for k in EVENTS)):
                w.writerow([int(i), _cell(float(t)), _sensor_cell(s)])
        if "score" in fields:
            f.write("# score\n")
            w.writerow(["trajectory_index"] + [_cell(float(t)) for t in fields["score_time_s"]])
            for i, row in zip(fields["trajectory_index"], fields["score"]):
                w.writerow([int(i)] + [_cell(float(x)) for x in row])


__all__ = ["FORMATS", "REQUIRED", "EVENTS", "META", "PredictionsError", "Predictions", "READERS",
           "read_raw", "load_predictions", "write_predictions"]
