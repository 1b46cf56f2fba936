"""End to end: a short fault scenario is detected, isolated and declared on time; Λ is
learnt once per configuration; the threads are shared as the backend needs."""

import os

import h5py
import numpy as np

from drinsgen.io.definitions import SENSOR_NAMES
from drinsgen.pipeline import run_shard


def _batch_inputs(rc):
    """What ``run_batch`` takes besides the run: the run's trajectory indices, their fault
    labels and Λ² per filter variant of the pass."""
    from drinsgen.model.faults import draw_labels
    from drinsgen.pipeline import filter_variants, normalisation_for
    sc = rc.scenario
    indices = list(rc.indices)
    labels = draw_labels(sc.faults, sc.seed, indices, sc.dt_s)
    return indices, labels, {v: normalisation_for(rc, v) for v in filter_variants(rc)}


def test_short_fault_scenario_end_to_end(make_run_config):
    rc = make_run_config("faults=cases", "duration_h=1.2",
                         "faults.cases=[{sensor:acc1_y,magnitude:2000,onset_s:2400},"
                         "{sensor:gyro2_z,magnitude:0.3,onset_s:2400}]",
                         "n_trajectories=2", "store.every_s=1")
    result = run_shard(rc)
    assert result.n_faults == 2 and result.n_correct == 2
    with h5py.File(result.path, "r") as f:
        d = f["diagnosis/d"][...]
        t = f["time_s"][...]
        v_time = f["verdicts/time_s"][...]
        v_sensor = f["verdicts/sensor"][...]
        assert list(v_sensor) == [SENSOR_NAMES.index("acc1_y"), SENSOR_NAMES.index("gyro2_z")]
        for b in range(2):
            # some sensor's d crossed the threshold exactly M = 160 s before the declared time
            # and stayed above it through the confirmation window
            k = int(np.nonzero(t == v_time[b])[0][0])
            above = d[b] > np.float32(100.0)
            confirming = above[k - 160:k + 1].all(0) & ~above[k - 161]
            assert confirming.any()
        delay = v_time - 2400.0
        assert 160 < delay[0] < 600 and 160 < delay[1] < 1200


#: a short run whose Λ is learnt (normalisation=auto), from a short calibration
CALIBRATED = ["faults=paper_mc", "faults.onset_window_h=[0.1,0.2]", "faults.fault_fraction=0.7",
              "duration_h=0.3", "store.every_s=10", "n_trajectories=3", "batch_size=3",
              "filter.calibration_h=0.5", "filter.calibration_skip_h=0.2",
              "filter.calibration_trajectories=4"]


def _datasets(path):
    """Every array of a shard file, by name."""
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[...])
                     if isinstance(obj, h5py.Dataset) else None)
    return out


def test_a_shard_alone_equals_the_same_shard_of_a_sweep_which_calibrates_once(tmp_path, monkeypatch):
    """Λ is learnt once per configuration: the second shard of a sweep reads the first's,
    and shard 1 generated alone (learning Λ itself) holds the same bits as shard 1 of the
    sweep, every array."""
    from conftest import run_config

    import drinsgen.pipeline as pipeline
    calls = []
    learn = pipeline._calibrated
    monkeypatch.setattr(pipeline, "_calibrated", lambda rc: calls.append(rc.shard) or learn(rc))
    sweep = [run_shard(run_config(*CALIBRATED, f"shard={s}", output_dir=str(tmp_path / "sweep")))
             for s in (0, 1)]
    assert calls == [0]
    alone = run_shard(run_config(*CALIBRATED, "shard=1", output_dir=str(tmp_path / "alone")))
    assert calls == [0, 1]
    a, b = _datasets(sweep[1].path), _datasets(alone.path)
    assert sorted(a) == sorted(b) and "filter/normalisation" in a
    assert not np.array_equal(a["filter/normalisation"], np.ones(9))  # learnt, not the default
    for name in a:
        assert np.array_equal(a[name], b[name], equal_nan=a[name].dtype.kind == "f"), name


def test_the_truth_made_one_chunk_ahead_in_its_thread_gives_the_same_shard(tmp_path, monkeypatch):
    """With more than one kernel thread the truth of chunk k + 1 is made in a thread of its
    own beside the filters of chunk k: every array of the shard has the bits of the serial
    pass (the realistic tier's cruise, error sources and four detectors, four chunks)."""
    import threading

    from conftest import run_config

    import drinsgen.pipeline as pipeline
    from drinsgen.truth.error_state import TruthSimulator
    overrides = [*CALIBRATED, "realism=marine", "trajectory=cruise", "faults=sweep",
                 "faults.onset_window_h=[0.1,0.2]", "detectors=[kf_bayes,stf_bayes,chi2,cusum]"]
    made_in = []
    step_chunk = TruthSimulator.step_chunk
    monkeypatch.setattr(TruthSimulator, "step_chunk", lambda self, *a, **k: (
        made_in.append(threading.current_thread().name) or step_chunk(self, *a, **k)))
    shards = {}
    for threads in (1, 2):
        monkeypatch.setattr(pipeline, "kernel_threads", lambda threads=threads: threads)
        made_in.clear()
        out = tmp_path / f"threads{threads}"
        shards[threads] = _datasets(run_shard(run_config(*overrides, output_dir=str(out))).path)
        # the run's own truth (not the calibration's): 1080 s in 300 s chunks
        assert made_in[-4:] == (["MainThread"] * 4 if threads == 1 else ["truth"] * 4)
    a, b = shards[1], shards[2]
    assert sorted(a) == sorted(b) and "observations/z" in a
    for name in a:
        assert np.array_equal(a[name], b[name], equal_nan=a[name].dtype.kind == "f"), name


def test_a_failure_in_the_pass_stops_the_truths_thread_before_it_is_raised(make_run_config, monkeypatch):
    """An exception while a chunk is filtered or written (here in ``on_chunk``) leaves no
    thread making the truth behind it: the thread is stopped and joined as it is raised."""
    import threading

    import pytest

    import drinsgen.pipeline as pipeline
    from drinsgen.pipeline import run_batch

    monkeypatch.setattr(pipeline, "kernel_threads", lambda: 2)
    rc = make_run_config("faults=none", "filter=kf", "duration_h=1", "n_trajectories=4")
    alive = []

    def on_chunk(chunk, *_):
        alive.append([t.name for t in threading.enumerate()].count("truth"))
        if len(alive) == 2:
            raise OSError("disk full")

    with pytest.raises(OSError, match="disk full") as failure:
        run_batch(rc, *_batch_inputs(rc), on_chunk)
    assert alive == [1, 1]
    # while the traceback (and so run_batch's frame) is still held
    assert failure.tb is not None and "truth" not in [t.name for t in threading.enumerate()]


def test_a_shard_waiting_for_the_calibration_lock_reads_what_its_holder_wrote(tmp_path, monkeypatch):
    """Two shards starting together: the one that finds the lock taken waits, then reads
    the Λ² that the holder wrote instead of learning its own."""
    import json
    import threading

    from conftest import run_config
    from filelock import FileLock

    import drinsgen.pipeline as pipeline

    def never(rc):
        raise AssertionError("calibrated although another shard held the lock and wrote Λ")
    monkeypatch.setattr(pipeline, "_calibrated", never)
    rc = run_config(*CALIBRATED, output_dir=str(tmp_path / "ds"))
    os.makedirs(rc.output_dir)
    cache = os.path.join(rc.output_dir, f".normalisation-{rc.data_hash()}.json")
    weights = [0.5, 0.25, 2.0, 1.0, 1.5, 3.0, 0.125, 4.0, 0.75]
    got = []
    with FileLock(cache + ".lock"):
        waiter = threading.Thread(target=lambda: got.append(pipeline.normalisation_for(rc)))
        waiter.start()
        waiter.join(0.5)
        assert waiter.is_alive() and not got  # blocked on the lock, not calibrating
        with open(cache, "w") as f:
            json.dump({"weights": weights}, f)
    waiter.join(30)
    assert len(got) == 1 and got[0].tolist() == weights


def test_a_shard_that_cannot_have_the_lock_learns_the_same_normalisation_itself(tmp_path, monkeypatch):
    """A lock held past the wait (a hung shard, a file system whose locks fail) does not stop
    a shard: it learns Λ² itself, the same as a shard with the folder to itself."""
    import subprocess
    import sys
    import time

    from conftest import run_config

    import drinsgen.pipeline as pipeline
    rc = run_config(*CALIBRATED, output_dir=str(tmp_path / "ds"))
    alone = pipeline.normalisation_for(run_config(*CALIBRATED, output_dir=str(tmp_path / "alone")))
    os.makedirs(rc.output_dir)
    cache = os.path.join(rc.output_dir, f".normalisation-{rc.data_hash()}.json")
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from filelock import FileLock; "
                               "l = FileLock(sys.argv[1]); l.acquire(); print('held', flush=True); "
                               "time.sleep(60)", cache + ".lock"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        monkeypatch.setattr(pipeline, "CALIBRATION_LOCK_WAIT_S", 0.5)
        t0 = time.perf_counter()
        w = pipeline.normalisation_for(rc)
        assert time.perf_counter() - t0 < 50  # did not wait for the holder
    finally:
        holder.kill()
    assert np.array_equal(w, alone) and os.path.exists(cache)


def test_the_thread_policy_gives_the_kernels_the_cores_and_eager_torch_one(monkeypatch):
    """backend=compiled: the kernels' pool gets the run's threads, PyTorch one (its
    element-wise work is too small to share, docs/performance.md); backend=torch keeps
    PyTorch's threads for its dense products; a bad count is refused before any work."""
    import numba
    import pytest
    import torch

    import drinsgen.backend as backend
    before = torch.get_num_threads(), numba.get_num_threads()
    monkeypatch.setattr(backend, "_kernel_threads", None)
    try:
        assert backend.kernel_threads() == min(torch.get_num_threads(), numba.config.NUMBA_NUM_THREADS)
        want = min(2, numba.config.NUMBA_NUM_THREADS)
        assert backend.set_threads(2, "compiled") == (1, want)
        assert torch.get_num_threads() == 1 and numba.get_num_threads() == want
        assert backend.kernel_threads() == want
        assert backend.set_threads(2, "torch") == (2, want) and torch.get_num_threads() == 2
        with pytest.raises(ValueError, match="threads: 0; allowed: 1 or more"):
            backend.set_threads(0, "compiled")
    finally:
        torch.set_num_threads(before[0])
        numba.set_num_threads(before[1])


def test_a_swallowed_ctrl_c_stops_the_pipeline_at_the_next_chunk(make_run_config):
    """A Ctrl-C that Python swallowed during a chunk (in a weakref callback) stops the run
    before the next chunk instead of letting it finish as if never interrupted."""
    import signal

    import pytest
    from conftest import swallowed_ctrl_c

    from drinsgen import cli
    from drinsgen.pipeline import run_batch

    rc = make_run_config("faults=none", "filter=kf", "duration_h=1", "n_trajectories=100")
    chunks = []

    def on_chunk(chunk, *_):
        chunks.append(chunk.k0)
        assert swallowed_ctrl_c() == [KeyboardInterrupt]

    before = signal.getsignal(signal.SIGINT)
    try:
        cli.install_interrupt_handler()
        with pytest.raises(KeyboardInterrupt):
            run_batch(rc, *_batch_inputs(rc), on_chunk)
    finally:
        signal.signal(signal.SIGINT, before)
    assert len(chunks) == 1  # 1 h at B = 100 is 12 chunks of 300 s
