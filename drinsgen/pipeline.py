"""One shard, end to end: simulate → filter → diagnose → write.

The shard's trajectories are processed in batches of ``batch_size`` (all tensors carry the
batch as their leading dimension) and each batch in time chunks of ``sim.chunk_s``, so
memory depends on the batch and chunk sizes, not on the duration or the shard size.  A
chunk holds at most :data:`CHUNK_TRAJECTORY_STEPS` trajectory-steps: a large batch takes
shorter chunks (the numbers do not depend on the chunk length).
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
import time
from dataclasses import dataclass, replace

import numpy as np
import torch

from .backend import describe
from .config import RunConfig
from .estimation.calibration import calibrate_normalisation
from .estimation.diagnosis import Diagnoser
from .estimation.filter import StrongTrackingFilter
from .io.definitions import Verdicts, correct_diagnosis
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


def normalisation_for(rc: RunConfig) -> np.ndarray:
    """Λ² for the rnstf variant: given in config, cached in the output folder, or learnt."""
    if rc.filter.normalisation != "auto":
        return np.asarray(rc.filter.normalisation, dtype=np.float64)
    if rc.filter.variant != "rnstf":
        return np.ones(9)
    cache = os.path.join(rc.output_dir, f".normalisation-{rc.data_hash()}.json")
    if os.path.exists(cache):
        with open(cache) as f:
            return np.asarray(json.load(f)["weights"], dtype=np.float64)
    t0 = time.perf_counter()
    # fault-free calibration trajectories in their own random namespace: Λ is the same for
    # every shard and batch size
    sc = replace(rc.scenario, duration_s=rc.filter.calibration_h * 3600.0, faults=FaultScenario())
    nominal = NominalModel(sc, rc.device)
    truth = make_truth(sc, range(rc.filter.calibration_trajectories), namespace=CALIBRATION,
                       device=rc.device, backend=rc.backend)
    n = rc.filter.calibration_trajectories
    bar = _progress(rc, n * rc.filter.calibration_h, "calibration (Λ)")
    try:
        w = calibrate_normalisation(nominal, truth, rc.filter, rc.torch_dtype, rc.device,
                                    rc.backend, on_chunk=lambda k: bar.update(n * k * sc.dt_s / 3600.0))
    finally:
        bar.close()
    log.info("residual normalisation learnt from a %d-trajectory, %.1f h fault-free run in %.1f s",
             rc.filter.calibration_trajectories, rc.filter.calibration_h, time.perf_counter() - t0)
    os.makedirs(rc.output_dir, exist_ok=True)
    tmp = cache + f".{os.getpid()}.tmp"
    with open(tmp, "w") as f:
        json.dump({"weights": w.tolist()}, f)
    os.replace(tmp, cache)
    return w


def _progress(rc: RunConfig, total_h: float, desc: str | None = None):
    enabled = rc.progress in ("on", True) or (rc.progress == "auto" and sys.stderr.isatty())
    from tqdm.auto import tqdm
    return tqdm(total=total_h, unit="traj·h", desc=desc or f"shard {rc.shard}", disable=not enabled,
                dynamic_ncols=True, bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} traj·h "
                "[{elapsed}<{remaining}, {rate_fmt}]")


def run_batch(rc: RunConfig, indices, labels: FaultLabels, weights, on_chunk=None):
    """Simulate, filter and diagnose trajectories ``indices``; ``on_chunk(chunk, x, z, out, d)``
    sees every chunk (the writer uses it).  Returns the verdicts and, per trajectory, the
    number of filter steps that needed a variance reset (0 in float64)."""
    sc = rc.scenario
    nominal = NominalModel(sc, rc.device)
    truth = make_truth(sc, indices, device=rc.device, labels=labels, backend=rc.backend)
    filt = StrongTrackingFilter(rc.filter, nominal, len(indices), rc.torch_dtype, rc.device,
                                weights=weights, backend=rc.backend)
    diag = Diagnoser(rc.diagnosis, sc.dt_s, labels.onset_s, rc.device, backend=rc.backend)
    for chunk in nominal.chunks(max_steps=CHUNK_TRAJECTORY_STEPS // len(indices)):
        x, z = truth.step_chunk(chunk, keep_truth=rc.store.truth)
        out = filt.run(chunk.phi, z)
        # one sum instead of a (B, n, 12) mask: NaN or ±inf anywhere makes it non-finite (the
        # estimates, in SI, are far too small for a finite sum to overflow)
        if not math.isfinite(float(out.theta.sum())):
            raise FloatingPointError(f"non-finite filter estimate near t = {float(chunk.t_s[-1]):.0f} s")
        d = diag.update(out.theta, chunk.t_s, unit=sensor_unit_si(out.theta))
        if on_chunk is not None:
            on_chunk(chunk, x, z, out, d)
    return diag.verdicts(), filt.variance_resets.numpy()


def _subset(labels: FaultLabels, sl: slice) -> FaultLabels:
    return FaultLabels(labels.sensor[sl], labels.onset_s[sl], labels.magnitude[sl],
                       labels.magnitude_class[sl], labels.kind, labels.ramp_s,
                       labels.magnitude_si[sl])


def run_shard(rc: RunConfig) -> ShardResult:
    """Generate (or skip, if complete for the same config) one shard file."""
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
    log.info("%s: %s, %s, device %s", path, describe(rc.backend), rc.dtype, rc.device)
    t0 = time.perf_counter()
    sc = rc.scenario
    indices = list(rc.indices)
    labels = draw_labels(sc.faults, sc.seed, indices, sc.dt_s)
    weights = normalisation_for(rc)
    stride = int(round(rc.store.every_s / sc.dt_s))
    n_store = sc.n_steps // stride
    time_s = (np.arange(1, n_store + 1) * stride) * sc.dt_s
    seeds = [trajectory_seed(sc.seed, i) for i in indices]
    writer = ShardWriter(path, rc, labels, seeds, time_s, weights)
    parts = []
    bar = _progress(rc, len(indices) * sc.duration_s / 3600.0)
    try:
        for b0 in range(0, len(indices), rc.batch_size):
            sl = slice(b0, min(b0 + rc.batch_size, len(indices)))
            nb = sl.stop - sl.start

            def on_chunk(chunk, x, z, out, d, b0=b0, nb=nb):
                k = chunk.k0 + 1 + np.arange(chunk.t_s.shape[0])  # global sample numbers
                keep = np.nonzero(k % stride == 0)[0]
                if len(keep):
                    s0 = int(k[keep[0]] // stride) - 1
                    sel = torch.as_tensor(keep, device=out.theta.device)
                    arrays = dict(residuals=out.residual[:, sel].cpu(),
                                  **{"estimates/theta": (out.theta[:, sel] / sensor_unit_si(sel)).cpu(),
                                     "diagnosis/d": d[:, sel].cpu(),
                                     "diagnosis/fading": out.fading[:, sel].cpu()})
                    if rc.store.truth:
                        arrays["truth/x"] = x[:, sel.to(x.device)].cpu()
                    writer.write(b0, s0, **arrays)
                bar.update(nb * chunk.t_s.shape[0] * sc.dt_s / 3600.0)

            parts.append(run_batch(rc, indices[sl], _subset(labels, sl), weights, on_chunk))
        verdicts = Verdicts(*[np.concatenate([getattr(p, f) for p, _ in parts])
                              for f in Verdicts.__dataclass_fields__])
        resets = int(sum(r.sum() for _, r in parts))
        if resets:
            log.warning("%s: the filter reset a lost variance at %d trajectory-steps (float32 "
                        "rounding in the unobservable common modes)", path, resets)
        seconds = time.perf_counter() - t0
        writer.finish(verdicts, rc.diagnosis.thresholds,
                      {"generation_seconds": seconds, "filter_variance_resets": resets})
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
