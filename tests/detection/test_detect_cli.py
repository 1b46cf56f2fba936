"""``drinsgen-detect`` end to end through its Python entry (``python -m drinsgen.detection``):
a built-in detector's predictions, the learned detector fitted and applied, one-line errors."""

import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from drinsgen.io.data import open_dataset
from drinsgen.pipeline import run_shard


#: Λ² close to the one the calibration learns for the default rnstf filter, given so that
#: the fixture skips the calibration run
NORMALISATION = "filter.normalisation=[0.245,0.243,0.247,0.0376,0.0376,1.59,1.26,0.996,0.997]"

def _run(*args, cwd=None):
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    return subprocess.run([sys.executable, "-m", "drinsgen.detection", *args], capture_output=True,
                          text=True, env=env, timeout=120, cwd=cwd)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from conftest import run_config
    out = tmp_path_factory.mktemp("detect-ds")
    run_shard(run_config("n_trajectories=6", "duration_h=2", "faults.onset_window_h=[0.8,1.4]",
                         "store.reduce=mean", NORMALISATION, output_dir=str(out)))
    return str(out)


def test_a_builtin_detector_writes_its_predictions(dataset, tmp_path):
    out = tmp_path / "cusum.h5"
    r = _run(f"hydra.run.dir={tmp_path}/h", f"dataset={dataset}", "detector=cusum", f"output={out}")
    assert r.returncode == 0, r.stderr
    assert f"predictions: {out}" in r.stdout
    ds = open_dataset(dataset)
    with h5py.File(out) as f:
        assert f.attrs["detector"] == "cusum" and f.attrs["config_hash"] == ds.attrs["config_hash"]
        assert bool(f.attrs["isolates"]) and f.attrs["drinsgen_version"]
        np.testing.assert_array_equal(f["trajectory_index"][...], ds.labels["trajectory_index"])
        assert f["detectors/cusum/alarm"].shape == (6,)
        assert f["detectors/cusum/curve/first_post_s"].shape[0] == 6


def test_the_learned_detector_is_fitted_then_applied(dataset, tmp_path):
    model = tmp_path / "models" / "learned.joblib"
    fit = _run(f"hydra.run.dir={tmp_path}/h", "fit=true", f"dataset={dataset}", "detector=learned",
               f"model={model}")
    assert fit.returncode == 0, fit.stderr
    assert model.exists() and "learned: logistic fitted on" in fit.stdout
    r = _run(f"hydra.run.dir={tmp_path}/h", f"dataset={dataset}", "detector=learned",
             f"model={model}", "learned.threshold=0.6", cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr
    (name,) = os.listdir(tmp_path / "predictions")  # the default output, under the cwd
    with h5py.File(tmp_path / "predictions" / name) as f:
        assert f.attrs["detector"] == "learned" and f.attrs["model"] == str(model)
        assert "P(fault) > 0.6" in f.attrs["description"]
        assert f["detectors/learned/alarm"][...].sum() > 0


@pytest.mark.parametrize("args, names", [
    (["detector=nope"], "detector: 'nope' is not one of the choices; allowed: rnstf_bayes, stf_bayes"),
    ([], "detector: missing; allowed: detector=NAME"),
    (["detector=learned"], "model: missing; allowed: model=FILE.joblib"),
    (["detector=cusum", "fit=true"], "fit: true fits a detector from a training dataset; allowed "
                                     "with detector=learned|sequence|window, not cusum"),
    (["detector=sequence", "fit=true", "model=m.pt"], "val: missing; allowed: val=PATH"),
    (["detector=sequence", "model=m.pt", "sequence.steps=3"],
     "sequence.steps: fixed when the model was fitted; allowed when applying one: none"),
    (["detector=window", "model=m.json", "learned.seed=1"], "learned.*: only for detector=learned"),
    (["detector=kf_bayes"], "kf_bayes reads the kf filter's outputs"),
    (["detector=cusum", "dataset=/nonexistent"], "/nonexistent: no such file or folder"),
    (["detector=learned", "model=/nonexistent.joblib"], "model: /nonexistent.joblib: no such file"),
])
def test_bad_input_is_one_line(dataset, tmp_path, args, names):
    r = _run(f"hydra.run.dir={tmp_path}", f"dataset={dataset}", *args)
    assert r.returncode != 0
    assert "Traceback" not in r.stderr, r.stderr
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("drinsgen-detect: "), r.stderr
    assert names in lines[0], r.stderr


def test_help():
    r = _run("--help")
    assert r.returncode == 0, r.stderr
    for text in ("dataset=PATH", "detector=NAME", "fit=true", "model=FILE", "learned.threshold",
                 "val=PATH", "sequence.steps", "window.width_s"):
        assert text in r.stdout
    assert "experiment" not in r.stdout  # the generator's groups are not drinsgen-detect's


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """Eight runs, about half of them fault-free (the window detector's threshold needs some)."""
    from conftest import run_config
    out = tmp_path_factory.mktemp("detect-mixed")
    run_shard(run_config("n_trajectories=8", "duration_h=2", "faults.onset_window_h=[0.8,1.4]",
                         "faults.fault_fraction=0.5", "store.reduce=mean", "seed=3",
                         NORMALISATION, output_dir=str(out)))
    return str(out)


def test_the_detectors_on_z_are_fitted_applied_and_ranked_by_drinseval(mixed, tmp_path):
    """sequence and window through drinsgen-detect, then ranked by drinseval beside the
    dataset's own detector."""
    import json
    ds = open_dataset(mixed)
    assert (ds.labels["fault_sensor"] < 0).any() and (ds.labels["fault_sensor"] >= 0).any()
    h = f"hydra.run.dir={tmp_path}/h"
    fits = {"sequence": ["val=" + mixed, "sequence.steps=20", "sequence.channels=8",
                         "sequence.levels=3", "sequence.crops_per_step=4"],
            "window": ["window.width_s=1200", "window.false_alarm_per_h=0.5"]}
    files = []
    for name, ext in (("sequence", "pt"), ("window", "json")):
        model = tmp_path / f"{name}.{ext}"
        fit = _run(h, "fit=true", f"dataset={mixed}", f"detector={name}", f"model={model}", *fits[name])
        assert fit.returncode == 0, fit.stderr
        assert model.exists() and f"{name}: " in fit.stdout and f"model: {model}" in fit.stdout
        out = tmp_path / f"{name}.h5"
        r = _run(h, f"dataset={mixed}", f"detector={name}", f"model={model}", f"output={out}")
        assert r.returncode == 0, r.stderr
        with h5py.File(out) as f:
            assert f.attrs["detector"] == name and f.attrs["model"] == str(model)
            assert "observations z" in f.attrs["description"]
            assert bool(f.attrs["isolates"]) == (name == "sequence")
        files.append(str(out))
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    r = subprocess.run([sys.executable, "-m", "drinsgen.evaluate", f"dataset={mixed}",
                        f"predictions=[{','.join(files)}]", f"output_dir={tmp_path / 'eval'}",
                        f"hydra.run.dir={tmp_path}/h"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    ranked = {row["detector"]: row for row in metrics["leaderboard"]}
    assert {"sequence", "window", "rnstf_bayes"} <= set(ranked)
    for name in ("sequence", "window"):  # ranked in detection, each with its ROC
        assert isinstance(ranked[name]["detection_rank"], int) and ranked[name]["auc"] is not None
    # by correct diagnosis only the isolating one (window names no sensor)
    assert isinstance(ranked["sequence"]["rank"], int) and ranked["window"]["rank"] is None
