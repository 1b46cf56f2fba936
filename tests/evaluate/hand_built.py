"""Hand-built datasets and detector records whose right answers are known by construction.

A dataset here is one shard of 1 h runs on a 60 s grid (``/time_s`` = 60, 120, … 3600 s),
written with the storage layer itself; its primary detector (``rnstf_bayes``) has a
``/detectors`` record whose statistic per stored interval is 0.5 everywhere and 2 (over
its threshold 1) in the interval of each of its alarms, as a built-in record of data
version 8 has.
"""

import os

import numpy as np
from conftest import run_config

from drinsgen.io.definitions import DetectorRecord, Verdicts, interval_index
from drinsgen.io.storage import ShardWriter
from drinsgen.model.faults import FaultLabels

NAN = np.nan
GRID_S = np.arange(1, 61) * 60.0
DURATION_S = 3600.0

# run: (true sensor, onset, magnitude, class) and verdicts
RUNS = [
    # sensor onset   mag   cls alarm first first_t post post_s post_t  n  n_pre
    (0,  1000.0, 0.1, 1, True, 0, 1500.0, True, 0, 1500.0, 1, 0),      # correct, 500 s
    (11, 2000.0, 1000.0, 1, True, 10, 2300.0, True, 10, 2300.0, 1, 0),  # detected, wrong sensor
    (4,  1000.0, 0.2, 2, False, -1, NAN, False, -1, NAN, 0, 0),       # missed
    (6,  3000.0, 2000.0, 2, True, 2, 500.0, True, 6, 3400.0, 2, 1),    # false alarm first, then right
    (-1, NAN, NAN, 0, False, -1, NAN, False, -1, NAN, 0, 0),          # fault-free, quiet
    (-1, NAN, NAN, 0, True, 7, 2000.0, False, -1, NAN, 1, 1),         # fault-free, a false alarm
]


def alarm_series(events, n_runs: int) -> np.ndarray:
    """(B, T) statistic per interval: 0.5, and 2 in the interval of each (run, time) event."""
    s = np.full((n_runs, len(GRID_S)), 0.5)
    for b, t in events:
        s[b, interval_index(GRID_S, np.array([t]))[0]] = 2.0
    return s


def verdicts_of(runs) -> Verdicts:
    """The (B,) verdicts of RUNS-style rows, normalised scores 0.5 before / 2 after."""
    col = lambda k, t: np.array([r[k] for r in runs], dtype=t)  # noqa: E731
    score_post = np.where(col(7, bool), 2.0, 0.5)
    return Verdicts(col(4, bool), col(5, np.int64), col(6, float), col(7, bool), col(8, np.int64),
                    col(9, float), col(10, np.int64), col(11, np.int64), np.full(len(runs), 0.5), score_post)


def events_of(runs) -> list[tuple[int, float]]:
    """Every alarm of RUNS-style rows: the first and, where later, the first after the onset."""
    out = []
    for b, r in enumerate(runs):
        if r[4]:
            out.append((b, r[6]))
        if r[7] and r[9] != r[6]:
            out.append((b, r[9]))
    return out


def table_of(runs, fault_sensor, fault_magnitude, verdicts: Verdicts | None = None, horizon_s: float = 3600.0):
    """The :class:`RunTable` of hand-built verdicts (default: no alarm) on a :class:`Runs`,
    with its labels: ``fault_time_s`` the fault runs' onsets (NaN for the others)."""
    from drinsgen.evaluate.metrics import RunTable
    n = len(runs.fault)
    if verdicts is None:
        none = np.full(n, -1)
        verdicts = Verdicts(np.zeros(n, bool), none, np.full(n, NAN), np.zeros(n, bool), none, np.full(n, NAN),
                            np.zeros(n, int), np.zeros(n, int), np.zeros(n), np.zeros(n))
    labels = {"fault_sensor": np.asarray(fault_sensor), "fault_magnitude": np.asarray(fault_magnitude),
              "fault_time_s": np.where(runs.fault, runs.onset_s, NAN)}
    return RunTable.of(DetectorRecord("hand_built", verdicts), runs, labels, horizon_s=horizon_s)


def write_dataset(folder, runs=RUNS, shard=0, design=("duration_h=1", "faults=none"), record=True):
    """One shard of ``runs`` (RUNS-style rows); the primary's ``/detectors`` record with its
    statistic per interval unless ``record`` is False (a dataset of data version < 8)."""
    rc = run_config(*design, f"n_trajectories={len(runs)}", f"shard={shard}", output_dir=str(folder))
    col = lambda k, t: np.array([r[k] for r in runs], dtype=t)  # noqa: E731
    labels = FaultLabels(col(0, np.int64), col(1, float), col(2, float), col(3, np.int64))
    B = len(runs)
    post = col(7, bool)
    score_post = np.zeros((B, 12))
    score_pre = np.zeros((B, 12))
    for b, r in enumerate(runs):
        if r[7]:
            score_post[b, r[8]] = 150.0 + b
        elif r[0] >= 0:
            score_post[b, r[0]] = 50.0
        score_pre[b, 3] = 300.0 if r[11] else 20.0 + b
    v = Verdicts(col(4, bool), col(5, np.int64), col(6, float), post, col(8, np.int64), col(9, float),
                 col(10, np.int64), col(11, np.int64), score_pre, score_post)
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, f"shard-{shard:05d}.h5")
    w = ShardWriter(path, rc, labels, list(range(B)), GRID_S, np.ones(9))
    T = len(GRID_S)
    w.write(0, 0, **{"residuals": np.zeros((B, T, 9)), "estimates/theta": np.zeros((B, T, 12)),
                     "diagnosis/d": np.ones((B, T, 12)), "diagnosis/fading": np.ones((B, T))})
    detectors = []
    if record:
        detectors.append(DetectorRecord("rnstf_bayes", verdicts_of(runs), None, True, "hand-built primary",
                                        alarm_series(events_of(runs), B)))
    w.finish(v, rc.diagnosis.thresholds, detectors=detectors)
    return path


def many_runs(n_fault: int = 48, n_free: int = 24, detected_every: int = 4) -> list:
    """RUNS-style rows of ``n_fault`` fault runs (sensor i mod 12, onset 600 + 37 i s) and
    ``n_free`` fault-free ones; the primary detects the fault runs with i mod
    ``detected_every`` ≠ 0, 300 s after the onset on the true sensor, and raises one false
    alarm at 1200 s on the first fault-free run."""
    rows = []
    for i in range(n_fault):
        sensor = i % 12
        onset = 600.0 + 37.0 * i
        mag = 0.1 if sensor < 6 else 1000.0
        if i % detected_every:
            t = onset + 300.0
            rows.append((sensor, onset, mag, 1, True, sensor, t, True, sensor, t, 1, 0))
        else:
            rows.append((sensor, onset, mag, 1, False, -1, NAN, False, -1, NAN, 0, 0))
    for j in range(n_free):
        if j == 0:
            rows.append((-1, NAN, NAN, 0, True, 3, 1200.0, False, -1, NAN, 1, 1))
        else:
            rows.append((-1, NAN, NAN, 0, False, -1, NAN, False, -1, NAN, 0, 0))
    return rows
