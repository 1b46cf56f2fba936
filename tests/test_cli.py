"""The commands as a newcomer meets them: one-line errors, no traceback, an app help,
Ctrl-C, and no folder of their own in the current one."""

import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest


def _run(*args, module="drinsgen", env=None):
    e = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True,
                          env=e, timeout=120)


def _last_line(text):
    return [line for line in text.splitlines() if line.strip()][-1]


@pytest.mark.parametrize("args, module, names", [
    (["n_trajectories=-3"], "drinsgen", "n_trajectories"),
    (["faults.sensor=gyro3_x"], "drinsgen", "faults.sensor: unknown sensor 'gyro3_x'; allowed: gyro1_x"),
    (["foo=1"], "drinsgen", "foo: unknown key; allowed: backend, batch_size,"),
    (["n_trajectorys=10"], "drinsgen", "n_trajectorys: unknown key; did you mean n_trajectories? allowed:"),
    (["faults.magnitud=3"], "drinsgen", "faults.magnitud: unknown key; did you mean faults.magnitude?"),
    (["threads=-3"], "drinsgen", "threads: must be an integer >= 0, got -3"),
    (["experiment=nope"], "drinsgen", "experiment/nope"),
    (["dataset=/nonexistent"], "drinsgen.evaluate", "/nonexistent"),
    ([], "drinsgen.evaluate", "dataset: missing"),
])
def test_bad_value_is_one_line(tmp_path, args, module, names):
    r = _run(f"hydra.run.dir={tmp_path}", *args, module=module)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    last = _last_line(r.stderr)
    assert names in last, r.stderr
    prog = "drinseval" if module.endswith("evaluate") else "drinsgen"
    assert last.startswith(f"{prog}: "), r.stderr
    assert len([line for line in r.stderr.splitlines() if line.strip()]) == 1, r.stderr


def test_full_error_keeps_the_traceback(tmp_path):
    r = _run(f"hydra.run.dir={tmp_path}", "n_trajectories=-3", env={"HYDRA_FULL_ERROR": "1"})
    assert r.returncode != 0
    assert "Traceback" in r.stderr and "n_trajectories" in r.stderr


def test_help():
    gen = _run("--help")
    assert gen.returncode == 0, gen.stderr
    for text in ("experiment=paper_table2", "n_trajectories=", "faults.sensor=",
                 "faults: cases, demo, none, paper_mc, single"):
        assert text in gen.stdout
    ev = _run("--help", module="drinsgen.evaluate")
    assert ev.returncode == 0, ev.stderr
    assert "dataset=PATH" in ev.stdout and "traces=" in ev.stdout
    assert "experiment" not in ev.stdout  # the generator's groups are not drinseval's


# ------------------------------------------------------------------- one error style, every command
PROGS = {"drinsgen": "drinsgen", "drinsgen.evaluate": "drinseval",
         "drinsgen.detection": "drinsgen-detect", "drinsgen.io.manifest": "drinsgen-verify"}


def _truncated_shard(folder):
    """A real HDF5 file cut short (as a broken download or a full disk leaves it), named as
    a shard."""
    folder.mkdir()
    path = folder / "shard-00000.h5"
    with h5py.File(path, "w") as f:
        f.attrs["schema"] = "drinsgen/1"
        f.create_dataset("x", data=np.arange(200_000.0))
    path.write_bytes(path.read_bytes()[:4096])
    return path


def _only_partial(folder):
    folder.mkdir()
    (folder / "shard-00002.h5.partial").write_bytes(b"\x89HDF\r\n")
    return folder / "shard-00002.h5.partial"


@pytest.mark.parametrize("module, args, names", [
    # a misspelt key: the closest allowed one
    ("drinsgen", ["n_trajectorys=10"], ["n_trajectorys: unknown key; did you mean n_trajectories?"]),
    ("drinsgen.evaluate", ["datset=x"], ["datset: unknown key; did you mean dataset?", "allowed: dataset,"]),
    ("drinsgen.evaluate", ["+datset=x"], ["datset: unknown key; did you mean dataset?"]),
    ("drinsgen.detection", ["datset=x"], ["datset: unknown key; did you mean dataset?"]),
    ("drinsgen.detection", ["learned.treshold=0.3"], ["learned.treshold: unknown key; did you mean learned.threshold?"]),
    ("drinsgen.io.manifest", ["x", "--manfest", "m.json"], ["--manfest: unknown option; did you mean --manifest?"]),
    # a wrong type: the key and what it must be
    ("drinsgen", ["n_trajectories=abc"], ["n_trajectories: 'abc' is not an integer; allowed: an integer"]),
    ("drinsgen", ["dtype=float16"], ["dtype: 'float16' is not one of the choices; allowed: float64, float32"]),
    ("drinsgen.evaluate", ["dataset=x", "fa_target_per_hour=often"], ["fa_target_per_hour: 'often' is not a number"]),
    ("drinsgen.detection", ["dataset=x", "detector=cusum", "batch=big"], ["batch: 'big' is not an integer"]),
    ("drinsgen.detection", ["dataset=x", "detector=cusm"], ["detector: 'cusm' is not one of the choices; allowed: rnstf_bayes"]),
    ("drinsgen.io.manifest", ["{tmp}", "--manifest", "{tmp}/not-json.json"], ["{tmp}/not-json.json: not a manifest (not JSON"]),
    # a missing file: its name
    ("drinsgen", ["experiment=quik"], ["experiment: unknown preset 'quik' (no conf/experiment/quik.yaml); "
                                       "did you mean experiment=quick? allowed: fault_free,"]),
    ("drinsgen.evaluate", ["dataset={tmp}/nowhere"], ["{tmp}/nowhere: no such file or folder"]),
    ("drinsgen.evaluate", ["dataset={tmp}/trunc", "predictions={tmp}/mine.h5"], ["{tmp}/trunc/shard-00000.h5"]),
    ("drinsgen.detection", ["dataset={tmp}/nowhere", "detector=cusum"], ["{tmp}/nowhere: no such file or folder"]),
    ("drinsgen.io.manifest", ["{tmp}/nowhere"], ["{tmp}/nowhere: no such file or folder"]),
    ("drinsgen.io.manifest", ["{tmp}/trunc", "--manifest", "{tmp}/none.json"], ["{tmp}/none.json: no such manifest file"]),
    # a truncated file: its name
    ("drinsgen", ["output_dir={tmp}/trunc", "filter=kf", "n_trajectories=2", "duration_h=0.2", "faults=none"],
     ["{tmp}/trunc/shard-00000.h5: a shard of another configuration (or an unreadable file) is in the way"]),
    ("drinsgen.evaluate", ["dataset={tmp}/trunc"], ["{tmp}/trunc/shard-00000.h5: not a readable HDF5 file (truncated"]),
    ("drinsgen.detection", ["dataset={tmp}/trunc", "detector=cusum"], ["{tmp}/trunc/shard-00000.h5: not a readable HDF5 file"]),
    ("drinsgen.io.manifest", ["{tmp}/trunc", "--manifest", "{tmp}/manifest.json"],
     ["{tmp}/trunc/shard-00000.h5: not a readable HDF5 file (truncated"]),
    # a folder holding only an incomplete shard: that shard, named
    ("drinsgen.evaluate", ["dataset={tmp}/partial"], ["found only an incomplete shard, {tmp}/partial/shard-00002.h5.partial"]),
    ("drinsgen.io.manifest", ["{tmp}/partial"], ["found only an incomplete shard, {tmp}/partial/shard-00002.h5.partial"]),
])
def test_user_error_is_one_line_with_status_2(tmp_path, module, args, names):
    _truncated_shard(tmp_path / "trunc")
    _only_partial(tmp_path / "partial")
    (tmp_path / "not-json.json").write_text("name: paper\n")
    (tmp_path / "manifest.json").write_text('{"shards": {"shard-00000.h5": {"arrays": {}}}, "config_hash": "0"}')
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    e = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    r = subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, env=e,
                       cwd=cwd, timeout=300)
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith(f"{PROGS[module]}: "), r.stderr
    for text in names:
        assert text.replace("{tmp}", str(tmp_path)) in lines[0], r.stderr
    assert not list(cwd.iterdir())  # a failed run leaves nothing in the current folder


def test_ctrl_c_during_a_shard_exits_130_without_traceback(tmp_path):
    """SIGINT while the shard is being written: one line, status 130, and the shard's
    .partial removed (as the line says)."""
    out = tmp_path / "ds"
    e = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    # long enough that the signal lands while the shard is written (about 10 s once compiled)
    p = subprocess.Popen([sys.executable, "-m", "drinsgen", f"output_dir={out}", "n_trajectories=8",
                          "duration_h=12", "faults=none", "filter=kf", "progress=off", "threads=1"],
                         cwd=tmp_path, env=e, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    partial = out / "shard-00000.h5.partial"
    deadline = time.monotonic() + 240  # the first run compiles the kernels
    while not partial.exists() and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert partial.exists(), p.communicate()
    time.sleep(0.5)  # into the simulation
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=120)
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert p.returncode == 130, stderr
    assert "Traceback" not in stderr and len(lines) == 1, stderr
    assert lines[0].startswith("drinsgen: interrupted (Ctrl-C); "), stderr
    assert "no shard-00000.h5.partial is left" in lines[0], stderr
    assert not partial.exists() and not (out / "shard-00000.h5").exists()


def test_no_folder_outside_output_dir(tmp_path):
    """A failed and a successful run of each command write only under their output (no
    Hydra outputs/ folder in the current one)."""
    e = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    small = ["n_trajectories=2", "duration_h=0.3", "faults=none", "filter=kf", "progress=off"]

    def run(module, *args):
        return subprocess.run([sys.executable, "-m", module, *args], cwd=tmp_path, env=e,
                              capture_output=True, text=True, timeout=300)

    assert run("drinsgen", "output_dir=failed", "n_trajectories=-3").returncode == 2
    assert run("drinsgen", "n_trajectories=x").returncode == 2  # fails while Hydra composes
    r = run("drinsgen", "output_dir=ds", *small)
    assert r.returncode == 0, r.stderr
    assert run("drinsgen.evaluate", "dataset=nowhere", "output_dir=ev").returncode == 2
    r = run("drinsgen.evaluate", "dataset=ds", "output_dir=ev", "figures=false")
    assert r.returncode == 0, r.stderr
    assert run("drinsgen.detection", "dataset=nowhere", "detector=cusum").returncode == 2
    r = run("drinsgen.detection", "dataset=ds", "detector=kf_bayes", "output=pred/kf.h5")
    assert r.returncode == 0, r.stderr
    # the failed generator run's folder is its output_dir (its run record), nothing else
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "ev", "failed", "pred"]
    assert sorted(p.name for p in (tmp_path / "failed").iterdir()) == [".hydra", "app.log"]
    assert (tmp_path / "ds" / "shard-00000.h5").exists() and (tmp_path / "ds" / ".hydra").is_dir()
    assert sorted(p.name for p in (tmp_path / "pred").iterdir()) == ["kf.h5"]
    # the run record in the dataset folder does not stop drinseval reading it
    r = run("drinsgen.evaluate", "dataset=.", "output_dir=ev2", "figures=false")
    assert r.returncode == 0, r.stderr


def test_a_ctrl_c_swallowed_by_a_callback_is_raised_again_at_the_next_check():
    """The race seen once in CI: the SIGINT landed in a weakref callback, Python ignored the
    KeyboardInterrupt, and the run finished with status 0.  With the commands' handler the
    request is kept and the next check raises it, once; a Ctrl-C that reached the command
    leaves nothing pending either."""
    from conftest import swallowed_ctrl_c

    from drinsgen import cli

    before = signal.getsignal(signal.SIGINT)
    try:
        cli.install_interrupt_handler()
        assert swallowed_ctrl_c() == [KeyboardInterrupt]  # Python did swallow it
        with pytest.raises(KeyboardInterrupt):
            cli.check_interrupt()
        cli.check_interrupt()  # raised once: nothing pending any more

        @cli.user_errors("drinsgen")
        def task(cfg):
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(10_000):
                pass

        with pytest.raises(SystemExit) as exit_:
            task(None)
        assert exit_.value.code == cli.INTERRUPTED_STATUS
        cli.check_interrupt()
    finally:
        signal.signal(signal.SIGINT, before)
