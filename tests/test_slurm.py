"""The cluster path on a real SLURM: a one-node slurmctld/slurmd on this machine
(scripts/slurm-local-cluster), sweeps through ``hydra/launcher=slurm`` (real sbatch, via
submitit), drinseval on the result, and a job killed by scancel mid-shard.

Needs root (the script apt-installs slurm-wlm and munge and runs the daemons); skipped
otherwise, or if the cluster cannot start, except under CI (CI=true) as root, where a
cluster that does not start is a failure.
"""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

from drinsgen.io.data import open_dataset, open_datasets
from drinsgen.io.storage import shard_status

pytestmark = pytest.mark.slurm

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "slurm-local-cluster"
STATE = os.environ.get("DRINSGEN_SLURM_DIR", "/tmp/drinsgen-slurm")

# about a second of computing per shard (6 runs × 0.5 h, 10 s storage, the truth stored
# too, fixed residual normalisation so that no job calibrates)
SMALL = ["faults=paper_mc", "faults.onset_window_h=[0.1,0.2]", "faults.fault_fraction=0.7",
         "n_trajectories=6", "duration_h=0.5", "store.every_s=10", "store.truth=true",
         "filter.normalisation=[1,1,1,1,1,1,1,1,1]", "progress=off"]
# about 15 s per shard on one core: still running when it is cancelled
LONG = ["faults=paper_mc", "faults.onset_window_h=[0.1,0.2]", "faults.fault_fraction=0.7",
        "n_trajectories=32", "duration_h=48", "filter.normalisation=[1,1,1,1,1,1,1,1,1]",
        "progress=off"]
N_SHARDS = 4
# the README's launcher, with one CPU per job so that two run at once on two cores
SLURM = ["hydra/launcher=slurm", "hydra.launcher.cpus_per_task=1", "hydra.launcher.mem_gb=1",
         "hydra.launcher.timeout_min=5"]
# attributes that differ between two runs of the same shard
VOLATILE_ATTRS = {"created", "generation_seconds", "config"}


def _ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


@pytest.fixture(scope="session")
def slurm_cluster():
    """The one-node cluster: started by the script (reused if it already runs, and then
    left running), stopped at the end of the session."""
    def unavailable(reason):
        if _ci() and os.geteuid() == 0:
            pytest.fail(f"CI as root: the local SLURM cluster must start: {reason}")
        pytest.skip(reason)

    if os.geteuid() != 0:
        pytest.skip("the local SLURM cluster needs root (apt-get install, daemons as root)")
    try:
        import hydra_plugins.hydra_submitit_launcher  # noqa: F401
    except ImportError:
        unavailable("hydra-submitit-launcher is not installed (pip install -e '.[test]')")
    if not (shutil.which("slurmctld") or os.path.exists("/usr/sbin/slurmctld")) \
            and shutil.which("apt-get") is None:
        unavailable("slurm-wlm is not installed and apt-get is not available")
    env = dict(os.environ, DRINSGEN_SLURM_DIR=STATE)
    running_before = subprocess.run([str(SCRIPT), "status"], env=env, capture_output=True,
                                    timeout=60).returncode == 0
    t0 = time.perf_counter()
    try:
        p = subprocess.run([str(SCRIPT), "start"], env=env, capture_output=True, text=True,
                           timeout=300)
    except subprocess.TimeoutExpired:
        unavailable("scripts/slurm-local-cluster start did not finish within 300 s")
    if p.returncode != 0:
        subprocess.run([str(SCRIPT), "stop"], env=env, capture_output=True, timeout=120)
        unavailable(f"scripts/slurm-local-cluster start failed (rc {p.returncode}):\n"
                    f"{p.stderr[-3000:]}")
    startup_s = time.perf_counter() - t0
    env["SLURM_CONF"] = os.path.join(STATE, "slurm.conf")
    print(f"\nlocal SLURM cluster up in {startup_s:.1f} s"
          f"{' (was running)' if running_before else ''}")
    try:
        yield SimpleNamespace(env=env, startup_s=startup_s)
    finally:
        if not running_before:
            subprocess.run([str(SCRIPT), "stop"], env=env, capture_output=True, timeout=120)


def drinsgen(env, *args, timeout=240):
    """``python -m drinsgen ARGS`` from the repository root; its output on failure."""
    p = subprocess.run([sys.executable, "-m", "drinsgen", *args], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, f"drinsgen {' '.join(args)} failed:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    return p


ACTIVE = "PD,CF,R,CG,S"  # squeue states of a job that has not ended


def active(env, job):
    return slurm_cmd(env, "squeue", "-h", "-j", job, "-t", ACTIVE, "-o", "%T", check=False).strip()


def slurm_cmd(env, *args, check=True):
    p = subprocess.run(list(args), env=env, capture_output=True, text=True, timeout=60)
    assert not check or p.returncode == 0, f"{' '.join(args)}: {p.stderr}"
    return p.stdout


def wait_for(condition, timeout_s, what, poll_s=0.2):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def shard_contents(path):
    """Every dataset's values and every attribute of a shard file, but the ones that carry
    the time of the run (``created``, ``generation_seconds``) or the output folder
    (``config`` without ``output_dir`` is kept)."""
    import yaml
    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            attrs = {k: v for k, v in obj.attrs.items() if k not in VOLATILE_ATTRS}
            if isinstance(obj, h5py.Dataset):
                out[name] = (obj[...], attrs)
            else:
                out[name + "/"] = (None, attrs)
        out["/"] = (None, {k: v for k, v in f.attrs.items() if k not in VOLATILE_ATTRS})
        config = yaml.safe_load(f.attrs["config"])
        config.pop("output_dir")
        out["/config"] = (None, config)
        f.visititems(visit)
    return out


def assert_same_value(a, b, where):
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            assert_same_value(a[k], b[k], f"{where}.{k}")
        return
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape, f"{where}: {a.dtype}{a.shape} vs {b.dtype}{b.shape}"
    assert np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"), f"{where}: values differ"


def assert_same_shard(a_path, b_path):
    a, b = shard_contents(a_path), shard_contents(b_path)
    assert a.keys() == b.keys(), f"{a_path} vs {b_path}: {sorted(a.keys() ^ b.keys())}"
    for name in a:
        (va, aa), (vb, ab) = a[name], b[name]
        if name == "/config":
            assert aa == ab, f"{b_path}: the configs differ"
            continue
        if va is not None:
            assert_same_value(va, vb, f"{b_path}:{name}")
        assert_same_value(aa, ab, f"{b_path}:{name} attrs")
    return sorted(n for n, (v, _) in a.items() if v is not None)


@pytest.fixture(scope="module")
def slurm_sweep(slurm_cluster, tmp_path_factory):
    """Four shards generated locally (Hydra's basic launcher: one process, in turn) and the
    same four through hydra/launcher=slurm."""
    base = tmp_path_factory.mktemp("slurm")
    env = slurm_cluster.env
    drinsgen(env, "-m", *SMALL, f"shard=range(0,{N_SHARDS})", f"output_dir={base / 'local'}",
             f"hydra.sweep.dir={base / 'multirun-local'}")
    t0 = time.perf_counter()
    p = drinsgen(env, "-m", *SMALL, f"shard=range(0,{N_SHARDS})", f"output_dir={base / 'slurm'}",
                 *SLURM, f"hydra.sweep.dir={base / 'multirun-slurm'}")
    sweep_s = time.perf_counter() - t0
    print(f"\nSLURM sweep of {N_SHARDS} shards: {sweep_s:.1f} s")
    return SimpleNamespace(base=base, local=base / "local", slurm=base / "slurm",
                           sweep_dir=base / "multirun-slurm", output=p.stdout + p.stderr,
                           sweep_s=sweep_s)


def test_slurm_sweep_gives_the_local_shards(slurm_sweep):
    s = slurm_sweep
    # the jobs really went through sbatch: one array, a task (and its logs) per shard
    tasks = sorted(d.name for d in (s.sweep_dir / ".submitit").iterdir() if d.is_dir() and "_" in d.name)
    assert len(tasks) == N_SHARDS and len({t.split("_")[0] for t in tasks}) == 1, tasks
    for t in tasks:
        assert (s.sweep_dir / ".submitit" / t / f"{t}_0_log.out").exists()
    assert "Submitit 'slurm' sweep output dir" in s.output
    for k in range(N_SHARDS):
        assert (s.sweep_dir / str(k) / "app.log").exists()
        log = (s.sweep_dir / str(k) / "app.log").read_text()
        assert f"shard-{k:05d}.h5: 6 runs" in log
    names = sorted(p.name for p in s.slurm.iterdir())
    assert names == [f"shard-{k:05d}.h5" for k in range(N_SHARDS)], names  # nothing partial
    for k in range(N_SHARDS):
        compared = assert_same_shard(s.local / f"shard-{k:05d}.h5", s.slurm / f"shard-{k:05d}.h5")
        assert {"residuals", "truth/x", "labels/fault_sensor", "verdicts/alarm", "scores/post"} <= set(compared)
    (ds,) = open_datasets(str(s.slurm))
    assert ds.n_runs == 6 * N_SHARDS
    assert np.array_equal(ds.labels["trajectory_index"], np.arange(6 * N_SHARDS))


def test_drinseval_on_the_slurm_folder(slurm_sweep, slurm_cluster):
    from drinsgen.evaluate.app import score_dataset
    from drinsgen.evaluate.metrics import compute_metrics
    out = slurm_sweep.base / "evaluation"
    p = subprocess.run([sys.executable, "-m", "drinsgen.evaluate", f"dataset={slurm_sweep.slurm}",
                        f"output_dir={out}", f"hydra.run.dir={slurm_sweep.base / 'outputs-eval'}"],
                       cwd=ROOT, env=slurm_cluster.env, capture_output=True, text=True, timeout=180)
    assert p.returncode == 0, p.stderr[-3000:]
    m = json.loads((out / "metrics.json").read_text())
    assert (out / "report.md").exists() and list((out / "figures").glob("*.png"))
    assert m["n_runs"] == 6 * N_SHARDS and len(m["paths"]) == N_SHARDS
    # the same scores as the locally generated shards give
    local_ds = open_dataset(str(slurm_sweep.local))
    local = json.loads(json.dumps(compute_metrics(local_ds), default=float))
    # the leaderboard and the paired comparisons too (its detectors' full metrics name
    # their shards: not compared)
    scored = score_dataset(local_ds)
    for key in ("leaderboard", "comparisons"):
        ref = json.loads(json.dumps(scored[key], default=float))
        assert json.dumps(m.pop(key), sort_keys=True) == json.dumps(ref, sort_keys=True), key
    for key in ("dataset", "paths", "label", "detectors"):
        m.pop(key, None)
        local.pop(key, None)
    assert json.dumps(m, sort_keys=True) == json.dumps(local, sort_keys=True)


def test_scancel_mid_shard_leaves_no_complete_file_and_a_rerun_finishes_it(slurm_cluster, tmp_path):
    env = slurm_cluster.env
    out = tmp_path / "long"
    args = ["-m", *LONG, "shard=0,1", f"output_dir={out}", *SLURM]
    first = tmp_path / "multirun-1"
    launcher_log = open(tmp_path / "launcher-1.log", "w")
    launcher = subprocess.Popen([sys.executable, "-m", "drinsgen", *args, f"hydra.sweep.dir={first}"],
                                cwd=ROOT, env=env, stdout=launcher_log, stderr=subprocess.STDOUT)
    try:
        partial = out / "shard-00001.h5.partial"
        wait_for(lambda: partial.exists() or launcher.poll() is not None, 120,
                 "shard 1 to start writing")
        assert launcher.poll() is None, (tmp_path / "launcher-1.log").read_text()[-3000:]
        (array_id,) = [d.name for d in (first / ".submitit").iterdir() if d.name.isdigit()]
        task = f"{array_id}_1"
        assert active(env, task) == "RUNNING"
        slurm_cmd(env, "scancel", task)
        wait_for(lambda: not active(env, task), 60, f"job {task} to end")
        assert "JobState=CANCELLED" in slurm_cmd(env, "scontrol", "show", "job", task)
        # shard 0 finishes; the launcher then waits for task 1 for ever (no sacct without
        # accounting storage, so submitit cannot learn that it was cancelled): stop it
        wait_for(lambda: not active(env, f"{array_id}_0"), 120, "shard 0's job to end")
    finally:
        if launcher.poll() is None:
            launcher.terminate()
            try:
                launcher.wait(timeout=30)
            except subprocess.TimeoutExpired:
                launcher.kill()
                launcher.wait()
        launcher_log.close()
    done = out / "shard-00000.h5"
    killed = out / "shard-00001.h5"
    assert not killed.exists(), "a cancelled job left a file that looks complete"
    assert partial.exists()  # it was killed mid-shard, while writing
    with h5py.File(done, "r") as f:
        config_hash = f.attrs["config_hash"]
    assert shard_status(str(done), config_hash) == "complete"
    assert shard_status(str(killed), config_hash) == "missing"
    (ds,) = open_datasets(str(out))
    assert [s["shard"] for s in ds.shards] == [0]
    mtime = done.stat().st_mtime_ns

    # the same sweep again: shard 0 is skipped, shard 1 is generated
    second = tmp_path / "multirun-2"
    drinsgen(env, *args, f"hydra.sweep.dir={second}", timeout=240)
    assert done.stat().st_mtime_ns == mtime
    assert "already complete, skipped" in (second / "0" / "app.log").read_text()
    assert "already complete, skipped" not in (second / "1" / "app.log").read_text()
    assert not partial.exists()
    assert shard_status(str(killed), config_hash) == "complete"
    (ds,) = open_datasets(str(out))
    assert [s["shard"] for s in ds.shards] == [0, 1] and ds.n_runs == 64
    assert np.array_equal(ds.labels["trajectory_index"], np.arange(64))


def test_threads_follow_the_slurm_allocation(monkeypatch):
    """threads=0 in a SLURM job: the job's CPUs, not the node's (no cluster needed)."""
    from drinsgen.app import _threads
    monkeypatch.delenv("SLURM_CPUS_PER_TASK", raising=False)
    assert _threads(0) == (os.cpu_count() or 1)
    monkeypatch.setenv("SLURM_CPUS_PER_TASK", "1")
    assert _threads(0) == 1 and _threads(3) == 3
    monkeypatch.setenv("SLURM_CPUS_PER_TASK", "5")
    assert _threads(0) == 5
