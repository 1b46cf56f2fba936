"""The commands as a newcomer meets them: one-line errors, no traceback, an app help."""

import os
import subprocess
import sys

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
    assert r.returncode != 0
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
