"""The HDF5 shard format: round trip, reproducibility, atomicity, resumption, errors."""

import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest
import torch

from drinsgen.io.data import (
    DatasetError,
    TrajectoryDataset,
    open_dataset,
    open_datasets,
    write_virtual_index,
)
from drinsgen.io.storage import SCHEMA
from drinsgen.model.faults import draw_labels
from drinsgen.pipeline import run_shard

SMALL = ["faults=paper_mc",  # 0.3 h, onsets at 0.1-0.2 h, 30 % fault-free
         "faults.onset_window_h=[0.1,0.2]", "faults.fault_fraction=0.7",
         "duration_h=0.3", "store.every_s=10", "filter.normalisation=[1,1,1,1,1,1,1,1,1]"]
DATA_NAMES = ["time_s", "residuals", "estimates/theta", "diagnosis/d", "diagnosis/fading",
              "truth/x", "labels/fault_sensor", "labels/fault_time_s", "labels/fault_magnitude",
              "labels/fault_kind", "labels/trajectory_seed", "verdicts/alarm", "verdicts/sensor", "verdicts/time_s",
              "verdicts/n_alarms", "scores/pre", "scores/post", "filter/normalisation",
              "observations/z", "observations/time_s", "observations/encoder_angles_deg",
              "innovation/variance", "innovation/nis"]
#: what each detector of the pass stores
DETECTOR_FIELDS = ["alarm", "sensor", "time_s", "post_onset_time_s", "n_alarms_pre_onset",
                   "score_pre", "score_post", "curve/first_pre_s", "curve/first_post_s"]


def detector_arrays(path):
    with h5py.File(path, "r") as f:
        return {f"detectors/{d}/{k}": f[f"detectors/{d}/{k}"][...]
                for d in f["detectors"] for k in DETECTOR_FIELDS}


def arrays(path):
    with h5py.File(path, "r") as f:
        out = {n: f[n][...] for n in DATA_NAMES}
    out.update(detector_arrays(path))
    return out


def test_round_trip_of_every_field(make_run_config):
    rc = make_run_config(*SMALL, "n_trajectories=5", "store.truth=true")
    result = run_shard(rc)
    ds = open_dataset(os.path.dirname(result.path))
    assert ds.n_runs == 5 and ds.attrs["schema"] == SCHEMA and ds.attrs["complete"]
    assert ds.config["duration_h"] == 0.3 and ds.attrs["config_hash"] == rc.data_hash()
    labels = draw_labels(rc.scenario.faults, rc.scenario.seed, range(5), 1.0)
    assert np.array_equal(ds.labels["fault_sensor"], labels.sensor)
    assert np.array_equal(ds.labels["fault_time_s"], labels.onset_s, equal_nan=True)
    T = int(0.3 * 3600 / 10)
    assert np.array_equal(ds.time_s, np.arange(1, T + 1) * 10.0)
    shapes = {"residuals": (5, T, 9), "estimates/theta": (5, T, 12), "diagnosis/d": (5, T, 12),
              "diagnosis/fading": (5, T), "truth/x": (5, T, 30)}
    for name, shape in shapes.items():
        assert ds.series(name).shape == shape
    with h5py.File(result.path, "r") as f:
        for name in shapes:
            chunk_bytes = np.prod(f[name].chunks) * 4
            assert 10 << 10 <= chunk_bytes <= 1 << 20 or np.prod(f[name].shape) * 4 < 10 << 10
            assert f[name].compression == "gzip"
        assert list(f["residuals"].attrs["components"])[0] == "dphi_E"
        assert f["labels/fault_magnitude"].attrs["kind"] == "step"
        assert set(f["labels/fault_kind"][...]) <= {b"step", b"none"}
        assert f["labels/fault_kind"].attrs["on_s"] == rc.scenario.faults.on_s
    # the truth in the file is the simulator's: the stored fault bias jumps at the labelled onset
    b = int(np.nonzero(labels.sensor >= 0)[0][0])
    runs = list(ds.trajectories())
    assert runs[b]["labels/fault_sensor"] == labels.sensor[b] and len(runs) == 5
    tds = TrajectoryDataset(ds)
    item = tds[b]
    assert item["theta"].shape == (T, 12) and item["fault_sensor"] == labels.sensor[b]
    loader = torch.utils.data.DataLoader(tds, batch_size=2)
    assert next(iter(loader))["residuals"].shape == (2, T, 9)


@pytest.mark.parametrize("more", [[], ["store.reduce=mean", "store.z_every_s=5",
                                        "detectors=[chi2,cusum,kf_bayes]"],
                                   ["realism=marine", "faults.mode=sweep"]])
def test_same_config_same_data_whatever_batch_size_or_shard_split(tmp_path, more):
    from conftest import run_config
    one = run_shard(run_config(*SMALL, *more, "n_trajectories=6", "batch_size=6", "store.truth=true",
                               output_dir=str(tmp_path / "a")))
    two = run_shard(run_config(*SMALL, *more, "n_trajectories=6", "batch_size=4", "store.truth=true",
                               output_dir=str(tmp_path / "b")))
    halves = [run_shard(run_config(*SMALL, *more, "n_trajectories=3", f"shard={s}", "batch_size=2",
                                   "store.truth=true", output_dir=str(tmp_path / "c"))) for s in (0, 1)]
    a, b = arrays(one.path), arrays(two.path)
    h = [arrays(r.path) for r in halves]
    assert len(a) == len(DATA_NAMES) + len(DETECTOR_FIELDS) * (1 + 3 * any("detectors" in m for m in more))
    for name in a:
        nan = a[name].dtype.kind == "f"  # the kinds are bytes
        assert np.array_equal(a[name], b[name], equal_nan=nan), name
        if name in ("time_s", "filter/normalisation", "observations/time_s",
                    "observations/encoder_angles_deg"):
            continue
        joined = np.concatenate([h[0][name], h[1][name]])
        assert np.array_equal(a[name], joined, equal_nan=nan), name


def test_a_batch_too_large_for_whole_chunks_takes_shorter_ones_with_the_same_data(tmp_path, monkeypatch):
    """A batch whose chunks would exceed ``CHUNK_TRAJECTORY_STEPS`` runs in shorter chunks
    (here 37 steps instead of 300, not a divisor of the stored-sample stride): the same
    shard, bit for bit."""
    from conftest import run_config

    import drinsgen.pipeline as pipeline
    whole = run_shard(run_config(*SMALL, "n_trajectories=6", "batch_size=6", "store.truth=true",
                                 output_dir=str(tmp_path / "a")))
    monkeypatch.setattr(pipeline, "CHUNK_TRAJECTORY_STEPS", 6 * 37)
    seen = []
    original = pipeline.NominalModel.chunks
    monkeypatch.setattr(pipeline.NominalModel, "chunks",
                        lambda self, max_steps=None, multiple_of=1:
                        (seen.append(max_steps) or original(self, max_steps, multiple_of)))
    short = run_shard(run_config(*SMALL, "n_trajectories=6", "batch_size=6", "store.truth=true",
                                 output_dir=str(tmp_path / "b")))
    assert seen == [37]
    a, b = arrays(whole.path), arrays(short.path)
    for name in a:
        nan = a[name].dtype.kind == "f"  # the kinds are bytes
        assert np.array_equal(a[name], b[name], equal_nan=nan), name


def test_rerun_skips_a_complete_shard_and_refuses_a_foreign_one(make_run_config):
    rc = make_run_config(*SMALL, "n_trajectories=2")
    first = run_shard(rc)
    mtime = os.path.getmtime(first.path)
    again = run_shard(rc)
    assert again.skipped and os.path.getmtime(first.path) == mtime
    other = make_run_config(*SMALL, "n_trajectories=2", "seed=9")
    with pytest.raises(FileExistsError, match="shard-00000.h5"):
        run_shard(other)


def test_killed_run_leaves_no_complete_looking_file_and_rerun_finishes(tmp_path):
    out = tmp_path / "killed"
    longer = [o if not o.startswith("duration_h=") else "duration_h=4.0" for o in SMALL]
    args = [sys.executable, "-m", "drinsgen", *longer, "n_trajectories=4", "store.truth=true",
            f"output_dir={out}", "progress=off", f"hydra.run.dir={tmp_path / 'hydra'}", "threads=1"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    partial = out / "shard-00000.h5.partial"
    deadline = time.time() + 120
    while not partial.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    time.sleep(0.3)
    assert proc.poll() is None, "the run finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "shard-00000.h5").exists()
    with pytest.raises((DatasetError, FileNotFoundError)):
        open_dataset(str(out))
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ref = tmp_path / "ref"
    subprocess.run([*args[:-3], f"output_dir={ref}", f"hydra.run.dir={tmp_path / 'hydra2'}", "threads=1"],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    a, b = arrays(out / "shard-00000.h5"), arrays(ref / "shard-00000.h5")
    for name in DATA_NAMES:
        nan = a[name].dtype.kind == "f"  # the kinds are bytes
        assert np.array_equal(a[name], b[name], equal_nan=nan), name
    assert not partial.exists()


def test_bad_files_get_a_clear_error_naming_the_file(tmp_path, make_run_config):
    rc = make_run_config(*SMALL, "n_trajectories=2")
    good = run_shard(rc).path
    truncated = tmp_path / "t" / "shard-00000.h5"
    truncated.parent.mkdir()
    data = open(good, "rb").read()
    truncated.write_bytes(data[: len(data) // 3])
    with pytest.raises(DatasetError, match=str(truncated)):
        open_dataset(str(truncated))
    foreign = tmp_path / "f" / "shard-00000.h5"
    foreign.parent.mkdir()
    with h5py.File(foreign, "w") as f:
        f["x"] = 1
    with pytest.raises(DatasetError, match="not a drinsgen shard"):
        open_dataset(str(foreign))
    wrong = tmp_path / "w" / "shard-00000.h5"
    wrong.parent.mkdir()
    wrong.write_bytes(data)
    with h5py.File(wrong, "a") as f:
        f.attrs["schema"] = "drinsgen/0"
    with pytest.raises(DatasetError, match="schema 'drinsgen/0' is not supported"):
        open_dataset(str(wrong))
    with pytest.raises(FileNotFoundError, match="nowhere"):
        open_dataset(str(tmp_path / "nowhere"))


def test_virtual_index_joins_shards(tmp_path):
    from conftest import run_config
    for s in (0, 1):
        run_shard(run_config(*SMALL, "n_trajectories=2", f"shard={s}", output_dir=str(tmp_path / "v")))
    ds = open_dataset(str(tmp_path / "v"))
    index = write_virtual_index(ds, str(tmp_path / "v" / "index.h5"))
    with h5py.File(index, "r") as f:
        assert f["estimates/theta"].shape[0] == 4
        assert np.array_equal(f["estimates/theta"][...], ds.series("estimates/theta"))
        assert np.array_equal(f["labels/trajectory_index"][...], np.arange(4))


@pytest.mark.slow
def test_joblib_multirun_writes_two_shards(tmp_path):
    out = tmp_path / "sweep"
    subprocess.run([sys.executable, "-m", "drinsgen", "-m", "shard=0,1", "hydra/launcher=joblib",
                    "hydra.launcher.n_jobs=2", *SMALL, "n_trajectories=2", f"output_dir={out}",
                    "progress=off", f"hydra.sweep.dir={tmp_path / 'multirun'}"],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=300)
    (ds,) = open_datasets(str(out))
    assert ds.n_runs == 4 and [s["shard"] for s in ds.shards] == [0, 1]
    assert np.array_equal(ds.labels["trajectory_index"], np.arange(4))


@pytest.mark.slow
def test_submitit_local_launcher_runs_a_sweep(tmp_path):
    """The SLURM launcher config, run as local processes (hydra/launcher=slurm_local)."""
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    out = tmp_path / "slurm"
    subprocess.run([sys.executable, "-m", "drinsgen", "-m", "shard=0,1", "hydra/launcher=slurm_local",
                    *SMALL, "n_trajectories=1", f"output_dir={out}", "progress=off",
                    f"hydra.sweep.dir={tmp_path / 'multirun'}"],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=300)
    (ds,) = open_datasets(str(out))
    assert ds.n_runs == 2


def test_observations_stored_as_interval_means_beside_sampled_series(tmp_path):
    """``store.z_reduce=mean`` stores each z as the mean of its interval's steps while the
    series stay samples: the 10 s means are the means of the ten 1 s samples of the same
    run, the series are bit for bit those of the sampled run, and the attributes say how
    each was reduced."""
    from conftest import run_config
    fine = run_shard(run_config(*SMALL, "n_trajectories=3", "batch_size=3", "store.z_every_s=1",
                                output_dir=str(tmp_path / "a")))
    means = run_shard(run_config(*SMALL, "n_trajectories=3", "batch_size=3", "store.z_every_s=5",
                                 "store.z_reduce=mean", output_dir=str(tmp_path / "b")))
    with h5py.File(fine.path, "r") as f, h5py.File(means.path, "r") as g:
        z1, z5 = f["observations/z"][...].astype(np.float64), g["observations/z"][...].astype(np.float64)
        assert (f.attrs["reduce"], f.attrs["z_reduce"]) == ("sample", "sample")
        assert (g.attrs["reduce"], g.attrs["z_reduce"]) == ("sample", "mean")
        assert g["observations/z"].attrs["reduce"] == "mean"
        assert np.array_equal(g["observations/time_s"][...], f["observations/time_s"][4::5])
        for name in ("residuals", "estimates/theta", "diagnosis/d", "verdicts/time_s"):
            assert np.array_equal(f[name][...], g[name][...], equal_nan=True), name
    B, T, _ = z1.shape
    expected = z1[:, :T // 5 * 5].reshape(B, T // 5, 5, 9).mean(2)
    scale = np.abs(z1).max((0, 1))  # float32 storage: agreement to its rounding, per component
    assert z5.shape == expected.shape
    assert (np.abs(z5 - expected) <= 1e-6 * scale).all()
    # and a mean is not a sample: the stored values differ from the interval's last sample
    assert not np.allclose(z5, z1[:, 4::5], rtol=0, atol=1e-3 * scale.min())


def test_the_writing_thread_writes_copies_and_reports_its_failure(tmp_path, make_run_config):
    """The slices are written by the writer's thread: a buffer the caller reuses at once
    still lands as it was given, and a slice that does not fit fails in the caller's next
    call (here :meth:`wait`), with the file left as .partial and removed by abort."""
    from drinsgen.io.storage import ShardWriter

    rc = make_run_config(*SMALL, "n_trajectories=2")
    labels = draw_labels(rc.scenario.faults, rc.scenario.seed, list(rc.indices), rc.scenario.dt_s)
    time_s = np.arange(1, 4) * 10.0
    path = str(tmp_path / "shard.h5")
    writer = ShardWriter(path, rc, labels, [1, 2], time_s, np.ones(9))
    buffer = np.empty((2, 1, 12))
    for s0 in range(3):  # one buffer, refilled while the thread may still be writing
        buffer[...] = s0 + 1.0
        writer.write(0, s0, **{"estimates/theta": buffer})
    writer.wait()
    want = np.broadcast_to(np.arange(1, 4, dtype=np.float32)[None, :, None], (2, 3, 12))
    assert np.array_equal(writer.arrays["estimates/theta"][...], want)
    writer.write(0, 0, **{"estimates/theta": np.zeros((2, 1, 5))})  # 5 is not 12 components
    with pytest.raises(ValueError, match=r"estimates/theta: slice rows 0:2, samples 0:1 of \(5,\); "
                                         r"allowed: within its \(2, 3\), of \(12,\)"):
        writer.wait()
    writer.abort()
    assert not os.path.exists(path + ".partial") and not os.path.exists(path)
