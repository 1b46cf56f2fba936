"""One shard, end to end: simulate → filter → diagnose → write.

The shard's trajectories are processed in batches of ``batch_size`` (all tensors carry the
batch as their leading dimension) and each batch in time chunks of ``sim.chunk_s``, so
memory depends on the batch and chunk sizes, not on the duration or the shard size.  A
chunk holds at most :data:`CHUNK_TRAJECTORY_STEPS` trajectory-steps: a large batch takes
shorter chunks (the numbers do not depend on the chunk length).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import sys
import time
from dataclasses import dataclass, replace

import numpy as np
import torch

from .backend import describe, kernel_threads, one_ahead
from .cli import check_interrupt
from .config import RunConfig
from .detection import (AlarmTracker, BayesDetector, DetectorInput, DetectorMeta, decision,
                        make_detector, variant_needed)
from .detection.settings import VARIANT_OF
from .estimation.calibration import calibrate_normalisation
from .estimation.diagnosis import Diagnoser
from .estimation.filter import StrongTrackingFilter, unseen_bias_sums
from .io.decimate import Decimator, chunk_multiple
from .io.definitions import DetectorRecord, Verdicts, concatenate_records, correct_diagnosis
from .io.storage import ShardWriter, shard_filename, shard_status
from .model.faults import FaultLabels, FaultScenario, draw_labels
from .model.nominal import NominalModel
from .model.streams import CALIBRATION, trajectory_seed
from .model.units import sensor_unit_si
from .truth import make_truth

log = logging.getLogger("drinsgen")

#: the most trajectory-steps (batch × steps) per chunk.  Beyond it the per-chunk arrays
#: (B × n × 12 float64 estimates: 29 MB at 300 000) outgrow what the allocator recycles
#: (glibc serves blocks above 32 MB with fresh pages, each page faulted in anew every
#: chunk) and the caches: at B = 4000, 75-step chunks ran 1.16× faster than 300-step ones
#: (float32, 30 min, twice each); at B = 1000, 75-step chunks were 0.93× 300-step ones
CHUNK_TRAJECTORY_STEPS = 300_000
#: how long a shard waits for another's calibration of Λ before learning it itself (s): a
#: calibration takes seconds; a holder that hangs, or a file system whose locks fail, must
#: not stop a sweep (the shard's own Λ has the same bits)
CALIBRATION_LOCK_WAIT_S = 600.0
#: whether a run with more than one thread on the CPU makes its truth one chunk ahead of its
#: filters, in a thread of its own (:func:`drinsgen.backend.one_ahead`; the same bits either
#: way); ``python -m drinsgen.bench --ahead`` turns it off to time the pass without it
TRUTH_AHEAD = True


@dataclass
class ShardResult:
    path: str
    skipped: bool
    n_runs: int
    n_faults: int
    n_alarms: int
    n_correct: int
    seconds: float

    def summary(self) -> str:
        what = "already complete, skipped" if self.skipped else f"{self.seconds:.1f} s"
        return (f"{self.path}: {self.n_runs} runs, {self.n_faults} with a fault, "
                f"{self.n_alarms} confirmed alarms, {self.n_correct} correct diagnoses ({what})")


def normalisation_for(rc: RunConfig, variant: str | None = None) -> np.ndarray:
    """Λ² of filter ``variant`` (default the configured one): for rnstf given in config,
    learnt once per configuration, or read from where it was learnt; ones for the others.

    The learnt Λ² is kept in the output folder as ``.normalisation-<data hash>.json`` (the
    hash leaves out the shard and the performance knobs, so every shard of a dataset, and
    every later run of it, reads the same file).  Shards that start together (a joblib or
    SLURM sweep) take a file lock beside it: the first calibrates and writes the file
    atomically, the others wait and read it, so a sweep calibrates once; one that cannot
    have the lock within :data:`CALIBRATION_LOCK_WAIT_S` learns Λ² itself.  Λ² is a function
    of the configuration alone (its own fault-free trajectories, random namespace
    ``CALIBRATION``), so a shard that calibrates for itself and one that reads another's
    file hold the same bits.

    Parameters
    ----------
    rc : RunConfig
        The run (``filter``, ``scenario``, ``output_dir``, dtype, device, backend).
    variant : {"rnstf", "stf", "kf"}, optional
        The filter variant; default ``rc.filter.variant``.

    Returns
    -------
    (9,) float64: Λ², one weight per observation, Λ_i² = 1 / mean(γ_i²) (paper eqs. 15-18,
    :mod:`drinsgen.estimation.calibration`).
    """
    if (variant or rc.filter.variant) != "rnstf":
        return np.ones(9)
    if rc.filter.normalisation != "auto":
        return np.asarray(rc.filter.normalisation, dtype=np.float64)
    from filelock import FileLock, Timeout
    cache = os.path.join(rc.output_dir, f".normalisation-{rc.data_hash()}.json")
    if os.path.exists(cache):  # written whole (os.replace), so readable once it exists
        return _read_normalisation(cache)
    os.makedirs(rc.output_dir, exist_ok=True)
    lock = FileLock(cache + ".lock", timeout=CALIBRATION_LOCK_WAIT_S)
    try:
        lock.acquire()
    except (Timeout, NotImplementedError) as ex:
        log.warning("no lock on %s within %.0f s (%s): learning Λ in this shard (the same bits)",
                    lock.lock_file, CALIBRATION_LOCK_WAIT_S, type(ex).__name__)
        return _learnt_once(rc, cache)
    try:
        return _learnt_once(rc, cache)
    finally:
        lock.release()


def _learnt_once(rc: RunConfig, cache: str) -> np.ndarray:
    """Λ² from ``cache`` if another shard wrote it meanwhile, else calibrated and written
    there atomically (a temporary file of this process, renamed)."""
    if os.path.exists(cache):
        log.info("residual normalisation read from %s", cache)
        return _read_normalisation(cache)
    w = _calibrated(rc)
    tmp = cache + f".{os.getpid()}.tmp"
    with open(tmp, "w") as f:
        json.dump({"weights": w.tolist()}, f)
    os.replace(tmp, cache)
    return w


def _read_normalisation(path: str) -> np.ndarray:
    with open(path) as f:
        return np.asarray(json.load(f)["weights"], dtype=np.float64)


def _calibrated(rc: RunConfig) -> np.ndarray:
    """Λ² learnt from ``filter.calibration_trajectories`` fault-free runs of
    ``filter.calibration_h`` (:func:`calibrate_normalisation`)."""
    t0 = time.perf_counter()
    # fault-free calibration trajectories in their own random namespace: Λ is the same for
    # every shard and batch size
    sc = replace(rc.scenario, duration_s=rc.filter.calibration_h * 3600.0, faults=FaultScenario())
    nominal = NominalModel(sc, rc.device, rc.implementation.transitions)
    truth = make_truth(sc, range(rc.filter.calibration_trajectories), namespace=CALIBRATION,
                       device=rc.device, steps=rc.implementation.truth)
    n = rc.filter.calibration_trajectories
    bar = _progress(rc, n * rc.filter.calibration_h, "calibration (Λ)")
    try:
        w = calibrate_normalisation(nominal, truth, rc.filter, rc.torch_dtype, rc.device,
                                    rc.implementation.filter, on_chunk=lambda k: bar.update(n * k * sc.dt_s / 3600.0))
    finally:
        bar.close()
    log.info("residual normalisation learnt from a %d-trajectory, %.1f h fault-free run in %.1f s",
             rc.filter.calibration_trajectories, rc.filter.calibration_h, time.perf_counter() - t0)
    return w


def _progress(rc: RunConfig, total_h: float, desc: str | None = None):
    enabled = rc.progress in ("on", True) or (rc.progress == "auto" and sys.stderr.isatty())
    from tqdm.auto import tqdm
    return tqdm(total=total_h, unit="traj·h", desc=desc or f"shard {rc.shard}", disable=not enabled,
                dynamic_ncols=True, bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} traj·h "
                "[{elapsed}<{remaining}, {rate_fmt}]")


def filter_variants(rc: RunConfig) -> list[str]:
    """The filter variants the pass runs: the configured one first, then those its other
    detectors read.

    Parameters
    ----------
    rc : RunConfig
        The run (``filter.variant``, ``detectors``, ``detection``).

    Returns
    -------
    list of str: variants of :data:`~drinsgen.estimation.filter.VARIANTS`, each once.
    """
    out = [rc.filter.variant]
    for name in rc.detectors:
        v = variant_needed(name, rc.detection)
        if v not in out:
            out.append(v)
    return out


def run_batch(rc: RunConfig, indices, labels: FaultLabels, weights: dict, on_chunk=None):
    """Simulate, filter, diagnose and run every detector on trajectories ``indices``.

    Parameters
    ----------
    rc : RunConfig
        The run (scenario, filter, diagnosis, detectors, store, dtype, device, implementation).
    indices : sequence of int
        The B trajectories' indices in the split (their random streams).
    labels : FaultLabels
        The B trajectories' fault labels, in the order of ``indices``.
    weights : dict of str to (9,) float64
        Λ² per filter variant of :func:`filter_variants` (:func:`normalisation_for`).
    on_chunk : callable, optional
        ``on_chunk(chunk, x, z, outputs, d)``, called after every chunk of n steps (the
        writer uses it): the nominal chunk, the true error state x (B, n, 30) (None from
        the compiled truth without ``store.truth``), the observations z (B, n, 9) (SI), the
        :class:`~drinsgen.estimation.forms.FilterOutput` per variant and the configured
        filter's decision function d (B, n, 12).

    Returns
    -------
    verdicts : Verdicts
        The configured filter's modified-Bayes verdicts (per-sensor scores), shapes (B,).
    resets : (B,) int
        Per trajectory, the filter steps that needed a variance reset (0 in float64).
    records : list of DetectorRecord
        One per detector of :func:`recorded_detectors`, in that order.
    """
    sc = rc.scenario
    nominal = NominalModel(sc, rc.device, rc.implementation.transitions)
    truth = make_truth(sc, indices, device=rc.device, labels=labels, steps=rc.implementation.truth)
    B = len(indices)
    filters = {v: StrongTrackingFilter(replace(rc.filter, variant=v), nominal, B, rc.torch_dtype,
                                       rc.device, weights=weights[v],
                                       form_type=rc.implementation.filter)
               for v in filter_variants(rc)}
    primary = rc.filter.variant
    # the modified-Bayes detectors are the Diagnoser of their filter (the configured filter's
    # is the paper's): its verdicts, and its confirmation statistic for the operating curve
    bayes = {name: VARIANT_OF[name] for name in recorded_detectors(rc) if name in VARIANT_OF}
    diagnosers = {v: Diagnoser(rc.diagnosis, sc.dt_s, labels.onset_s, rc.device,
                                step=rc.implementation.diagnosis)
                  for v in dict.fromkeys([primary, *bayes.values()])}
    # the other detectors see the navigation computer's data only; the trackers hold the onsets
    others = [make_detector(name, rc.detection, rc.diagnosis, rc.implementation.diagnosis,
                            rc.implementation.glr, rc.implementation.cusum)
              for name in rc.detectors if name not in bayes]
    meta = DetectorMeta(B, sc.dt_s, rc.diagnosis.sigma0, nominal=nominal, filter_settings=rc.filter)
    for det in others:
        det.reset(meta)
    grid_s = stored_times(rc)
    trackers = {name: AlarmTracker(labels.onset_s, verdicts=name not in bayes, grid_s=grid_s)
                for name in recorded_detectors(rc)}
    multiple = chunk_multiple(store_strides(rc), (rc.store.reduce, rc.store.observations_reduce))

    def simulated():
        for chunk in nominal.chunks(max_steps=CHUNK_TRAJECTORY_STEPS // B, multiple_of=multiple):
            yield (chunk, *truth.step_chunk(chunk, keep_truth=rc.store.truth))

    # the truth of chunk k + 1 is made beside the filters of chunk k (the same bits: it
    # depends on the chunks before it only); with more than one thread for the run and on
    # the CPU (on a GPU the calls are queued anyway), its kernels get half the threads: it
    # is about a quarter of the filters' work (docs/performance.md), so it keeps ahead on
    # any count of cores, and on two its one thread leaves the filters' kernels their two
    threads = kernel_threads()
    ahead = TRUTH_AHEAD and threads > 1 and torch.device(rc.device).type == "cpu"
    steps = one_ahead(simulated(), threads // 2, "truth") if ahead else simulated()
    with contextlib.closing(steps):  # a failure below stops the truth's thread at once
        for chunk, x, z in steps:
            # a Ctrl-C that Python swallowed (one landing in a weakref callback) stops here
            check_interrupt()
            outputs = {}
            for variant, filt in filters.items():
                out = filt.run(chunk.phi, z)
                # one sum instead of a (B, n, 12) mask: NaN or ±inf anywhere makes it non-finite
                # (the estimates, in SI, are far too small for a finite sum to overflow)
                if not math.isfinite(float(out.theta.sum())):
                    raise FloatingPointError(f"non-finite {variant} estimate near t = "
                                             f"{float(chunk.t_s[-1]):.0f} s")
                outputs[variant] = out
            unit = sensor_unit_si(outputs[primary].theta)
            d = {v: diag.update(outputs[v].theta, chunk.t_s, unit=unit) for v, diag in diagnosers.items()}
            for name, v in bayes.items():  # the curve only: the Diagnoser gives the verdicts
                trackers[name].update(diagnosers[v].statistic, None, chunk.t_s)
            if others:
                inputs = DetectorInput(chunk.t_s, z, {
                    v: {"residual": o.residual, "innovation_var": o.innovation_var, "nis": o.nis,
                        "theta": o.theta / unit, "fading": o.fading, **({"d": d[v]} if v in d else {})}
                    for v, o in outputs.items()}, phi=chunk.phi)
                for det in others:
                    statistic, sensor, state = decision(det.update(inputs))
                    trackers[det.name].update(statistic, sensor, chunk.t_s, state)
            if on_chunk is not None:
                on_chunk(chunk, x, z, outputs, d[primary])
    records = []
    for name in recorded_detectors(rc):
        if name in bayes:
            v = diagnosers[bayes[name]].verdicts()
            h = rc.diagnosis.thresholds
            v = replace(v, score_pre=(v.score_pre / h).max(1), score_post=(v.score_post / h).max(1))
            det = BayesDetector(name, bayes[name], rc.diagnosis)
        else:
            det = next(o for o in others if o.name == name)
            v = trackers[name].verdicts()
        records.append(DetectorRecord(name, v, trackers[name].curve(), det.isolates, det.description,
                                      trackers[name].statistic_max()))
    return diagnosers[primary].verdicts(), filters[primary].variance_resets.numpy(), records


def recorded_detectors(rc: RunConfig) -> list[str]:
    """The detectors whose records a shard stores under ``/detectors``: ``rc.detectors``, and
    the configured filter's modified-Bayes test first when they do not name it (the paper's
    detector always has its record, with the per-interval maxima the scorer reads).

    Parameters
    ----------
    rc : RunConfig
        The run (``detectors``, ``filter.variant``).

    Returns
    -------
    list of str: detector names.
    """
    primary = f"{rc.filter.variant}_bayes"
    return list(rc.detectors) if primary in rc.detectors else [primary, *rc.detectors]


def stored_times(rc: RunConfig) -> np.ndarray:
    """(T,) the stored sample times (s): every ``store.every_s``, each its interval's end.

    Parameters
    ----------
    rc : RunConfig
        The run (``store.every_s``, ``scenario.n_steps`` and ``dt_s``).

    Returns
    -------
    (T,) float64: t_j = j · stride · dt_s for j = 1 … n_steps // stride (s).
    """
    stride = store_strides(rc)[0]
    return (np.arange(1, rc.scenario.n_steps // stride + 1) * stride) * rc.scenario.dt_s


def store_strides(rc: RunConfig) -> tuple[int, int]:
    """Filter steps per stored sample of the series and of the observations.

    Parameters
    ----------
    rc : RunConfig
        The run (``store.every_s``, ``store.z_every_s``, ``scenario.dt_s``).

    Returns
    -------
    (stride, z_stride) : tuple of int
        round(every_s / dt_s) and round(z_every_s / dt_s) (``z_every_s`` defaults to
        ``every_s``).
    """
    dt = rc.scenario.dt_s
    z_every = rc.store.z_every_s if rc.store.z_every_s is not None else rc.store.every_s
    return int(round(rc.store.every_s / dt)), int(round(z_every / dt))


def side_information(sc, t_s: np.ndarray) -> dict[str, np.ndarray]:
    """What else the navigation computer knows at the observation times ``t_s`` (T,): each
    system's encoder angles (T, 2, 2) (deg; [system, outer/inner]) and the ship's nominal
    motion, its position (T, 3) (latitude, longitude in deg, height in m), velocity (T, 3)
    (ENU, m/s) and body rate (T, 3) (ω_nb^b, deg/s).  Shared by every trajectory.

    Parameters
    ----------
    sc : Scenario
        The scenario (its rotation scheme, the systems' offsets, the ship's motion).
    t_s : (T,) float64
        Observation times since the start of navigation (s).

    Returns
    -------
    dict of str to ndarray
        The four arrays, keyed by their dataset paths in the shard (``observations/…``).
    """
    t = torch.as_tensor(t_s, dtype=torch.float64)
    angles = [torch.stack(sc.rotation.encoder_angles(t - sc.offsets_s[k]), -1) for k in (0, 1)]
    nav = sc.motion.sample(t)
    deg = 180.0 / math.pi
    return {"observations/encoder_angles_deg": (torch.stack(angles, 1) * deg).numpy(),
            "observations/ship_position": torch.stack([nav["lat"] * deg, nav["lon"] * deg, nav["h"]], -1).numpy(),
            "observations/ship_velocity_enu_mps": nav["v"].numpy(),
            "observations/ship_rate_body_dps": (nav["w_nb_b"] * deg).numpy()}


def with_unseen_bias_sums(rc: RunConfig) -> RunConfig:
    """``rc`` with the bias sums its fading filters leave alone
    (:func:`~drinsgen.estimation.filter.unseen_bias_sums`) recorded in the resolved
    configuration as ``filter.unseen_bias_sums`` when there are any, and so in the data
    hash: they are found from the nominal model, once per shard, and change the data of
    the configurations that have them (synchronous rotation).  None with the default
    rotation offset: such a configuration keeps its hash.

    Parameters
    ----------
    rc : RunConfig
        The run (its scenario, filter settings, device and the filter's form type).

    Returns
    -------
    RunConfig: ``rc`` itself, or a copy whose ``resolved["filter"]`` names the unseen sums
    (``gyro_x`` … ``acc_z``).
    """
    if all(v == "kf" for v in filter_variants(rc)):
        return rc
    nominal = NominalModel(rc.scenario, rc.device, rc.implementation.transitions)
    unseen = unseen_bias_sums(nominal, rc.filter, rc.implementation.filter.covariance_form)
    if not unseen:
        return rc
    names = ("gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z")
    log.info("bias sums the observations hardly see (no fading along them): %s",
             ", ".join(names[k] for k in unseen))
    resolved = {**rc.resolved, "filter": {**rc.resolved.get("filter", {}),
                                          "unseen_bias_sums": [names[k] for k in unseen]}}
    return replace(rc, resolved=resolved)


def run_shard(rc: RunConfig) -> ShardResult:
    """Generate (or skip, if complete for the same config) one shard file.

    Parameters
    ----------
    rc : RunConfig
        The run: the shard (``shard``, ``indices``), where it goes (``output_dir``) and
        everything :func:`run_batch` needs; trajectories go ``batch_size`` at a time.

    Returns
    -------
    ShardResult: the file, whether it was skipped, the counts of runs, faults, confirmed
    alarms and correct diagnoses, and the generation time (s).

    Raises
    ------
    FileExistsError
        A shard of another configuration, or an unreadable file, is at the shard's path.
    """
    rc = with_unseen_bias_sums(rc)
    os.makedirs(rc.output_dir, exist_ok=True)
    path = os.path.join(rc.output_dir, shard_filename(rc.shard))
    status = shard_status(path, rc.data_hash())
    if status == "complete":
        import h5py
        with h5py.File(path, "r") as f:
            s = f["labels/fault_sensor"][:].astype(int)
            v = {k: f["verdicts"][k][:] for k in ("alarm", "n_alarms_pre_onset", "sensor")}
            n_correct = int(correct_diagnosis(v["alarm"], v["n_alarms_pre_onset"], v["sensor"], s).sum())
            return ShardResult(path, True, len(s), int((s >= 0).sum()), int(v["alarm"].sum()),
                               n_correct, 0.0)
    if status == "foreign":
        raise FileExistsError(
            f"{path}: a shard of another configuration (or an unreadable file) is in the way; "
            "choose another output_dir or remove it")
    log.info("%s: %s, %s, filter in %s form, device %s", path, describe(rc.backend), rc.dtype,
             rc.filter.form.replace("_", "-"), rc.device)
    t0 = time.perf_counter()
    sc = rc.scenario
    indices = list(rc.indices)
    labels = draw_labels(sc.faults, sc.seed, indices, sc.dt_s)
    weights = {v: normalisation_for(rc, v) for v in filter_variants(rc)}
    stride, z_stride = store_strides(rc)
    n_store, n_z = sc.n_steps // stride, sc.n_steps // z_stride
    time_s = stored_times(rc)
    z_time_s = (np.arange(1, n_z + 1) * z_stride) * sc.dt_s
    seeds = [trajectory_seed(sc.seed, i) for i in indices]
    writer = ShardWriter(path, rc, labels, seeds, time_s, weights[rc.filter.variant], z_time_s,
                         side_information(sc, z_time_s))
    series = Decimator(stride, rc.store.reduce, n_store)
    observations = Decimator(z_stride, rc.store.observations_reduce, n_z)
    truth_samples = Decimator(stride, "sample", n_store)
    parts = []
    bar = _progress(rc, len(indices) * sc.duration_s / 3600.0)
    try:
        for b0 in range(0, len(indices), rc.batch_size):
            sl = slice(b0, min(b0 + rc.batch_size, len(indices)))
            nb = sl.stop - sl.start

            def on_chunk(chunk, x, z, outputs, d, b0=b0, nb=nb):
                out = outputs[rc.filter.variant]
                for decimate, arrays in (
                        (series, {"residuals": out.residual, "innovation/variance": out.innovation_var,
                                  "innovation/nis": out.nis,
                                  "estimates/theta": out.theta / sensor_unit_si(out.theta),
                                  "diagnosis/d": d, "diagnosis/fading": out.fading}),
                        (observations, {"observations/z": z}),
                        (truth_samples, {"truth/x": x} if rc.store.truth else {})):
                    kept = decimate(chunk.k0, arrays) if arrays else None
                    if kept is not None:
                        writer.write(b0, kept[0], **{k: v.cpu() for k, v in kept[1].items()})
                bar.update(nb * chunk.t_s.shape[0] * sc.dt_s / 3600.0)

            parts.append(run_batch(rc, indices[sl], labels.subset(sl), weights, on_chunk))
        verdicts = Verdicts(*[np.concatenate([getattr(p[0], f) for p in parts])
                              for f in Verdicts.__dataclass_fields__])
        records = [concatenate_records([p[2][j] for p in parts]) for j in range(len(parts[0][2]))]
        resets = int(sum(p[1].sum() for p in parts))
        if resets:
            log.warning("%s: the filter reset a lost variance at %d trajectory-steps (float32 "
                        "rounding in the unobservable common modes)", path, resets)
        writer.wait()  # the series' last slices on disk, inside the generation time
        seconds = time.perf_counter() - t0
        writer.finish(verdicts, rc.diagnosis.thresholds,
                      {"generation_seconds": seconds, "filter_variance_resets": resets},
                      detectors=records)
    except BaseException:
        writer.abort()
        raise
    finally:
        bar.close()
    s = labels.sensor
    correct = correct_diagnosis(verdicts.alarm, verdicts.n_alarms_pre_onset, verdicts.sensor, s)
    return ShardResult(path, False, len(s), int((s >= 0).sum()), int(verdicts.alarm.sum()),
                       int(correct.sum()), seconds)


__all__ = ["run_shard", "run_batch", "normalisation_for", "ShardResult"]
