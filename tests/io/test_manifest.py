"""The named benchmark: a regenerated split matches its shipped manifest, a changed value is
named, the splits share no stream, and the README's learning loop runs on `mini`.

The shipped manifests were made with ``threads=1`` and ``DRINSGEN_512_BIT=0`` at the
size's batch size (datasets/manifests/README.md); here the split is regenerated with
another batch size, all threads and the default vector width: on an AVX-512 machine this
is also the check that the vector width changes the speed of the kernels, not their bits
(truth, filter and diagnosis alike)."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from conftest import run_config

from drinsgen.io import manifest as mf
from drinsgen.io.data import WindowDataset, open_dataset
from drinsgen.model.streams import trajectory_seed
from drinsgen.pipeline import run_shard

README = Path(__file__).resolve().parents[2] / "README.md"
BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def mini(tmp_path_factory):
    """paper-test-mini, generated here in batches of 20 and 12 (not the manifest's one of
    32) and stored without compression in other HDF5 chunks (not the manifest's gzip: the
    layout is no part of the data), and standing in for paper-train-mini too (a link: the
    tests that train read a split's files, not its seeds)."""
    root = tmp_path_factory.mktemp("benchmark") / "datasets"
    run_shard(run_config("benchmark=paper", "split=test", "size=mini", "batch_size=20",
                         "store.compression=none", "store.chunk_samples=100",
                         output_dir=str(root / "paper-test-mini")))
    (root / "paper-train-mini").symlink_to(root / "paper-test-mini")
    return root


@pytest.mark.slow
def test_a_regenerated_split_matches_its_shipped_manifest(mini, capsys):
    path = str(mini / "paper-test-mini")
    shipped = mf.find_manifest({"name": "paper", "version": 1, "split": "test", "size": "mini"})
    assert os.path.dirname(shipped) == mf.REPO_MANIFESTS
    assert mf.main([path]) == 0
    out = capsys.readouterr().out
    assert "matches paper-v1-test-mini: 1 shard(s), 32 runs" in out


@pytest.mark.slow
def test_verify_names_the_shard_and_array_that_differ(mini, tmp_path, capsys):
    copy = tmp_path / "copy"
    shutil.copytree(mini / "paper-test-mini", copy)
    with h5py.File(copy / "shard-00000.h5", "a") as f:
        f["observations/z"][3, 100, 2] += 1e-9
    assert mf.main([str(copy)]) == 1
    out = capsys.readouterr().out
    assert "differs from paper-v1-test-mini" in out
    assert re.search(r"^\s+shard-00000.h5: observations/z: differs$", out, flags=re.M)
    assert out.count("differs\n") == 1  # nothing else
    (copy / "shard-00000.h5").rename(copy / "shard-00001.h5")
    assert mf.main([str(copy)]) == 1
    out = capsys.readouterr().out
    assert "shard-00000.h5: missing" in out and "shard-00001.h5: not in the manifest" in out


def test_every_shipped_manifest_holds_the_hash_of_its_splits_configuration():
    """A change to what the config hash covers (a key added, a knob taken out) would leave
    every shipped manifest failing its split on the hash alone: each one's hash is the one
    this version computes for ``benchmark=NAME split=SPLIT size=SIZE``."""
    import json
    paths = sorted(Path(mf.REPO_MANIFESTS).glob("*.json"))
    assert len(paths) == 21  # 3 tiers × (3 splits × mini, full; test large)
    for p in paths:
        m = json.loads(p.read_text())
        rc = run_config(f"benchmark={m['name']}", f"split={m['split']}", f"size={m['size']}")
        assert rc.data_hash() == m["config_hash"], p.name


def test_splits_and_tiers_share_no_random_stream():
    seeds = {}
    for tier in ("paper", "sweep", "realistic"):
        for split in ("train", "val", "test"):
            rc = run_config(f"benchmark={tier}", f"split={split}", "size=full")
            seeds[tier, split] = {trajectory_seed(rc.scenario.seed, i) for i in rc.indices}
            assert rc.resolved["dataset_name"] == f"{tier}-{split}-full"
    names = list(seeds)
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            assert not seeds[names[a]] & seeds[names[b]], (names[a], names[b])


def test_a_benchmark_needs_its_split_and_size():
    with pytest.raises(ValueError, match=r"benchmark.size: not set \(benchmark=paper\); allowed: "):
        run_config("benchmark=paper", "split=test")
    with pytest.raises(ValueError, match=r"benchmark.name: not set \(no benchmark\)"):
        run_config("split=test")


@pytest.mark.slow
def test_windows_of_the_raw_observations(mini):
    ds = open_dataset(str(mini / "paper-train-mini"))
    w = WindowDataset(ds, window_s=1800, stride_s=600)
    T = len(w.time_s)
    per_run = (T - 1800) // 600 + 1
    assert len(w) == ds.n_runs * per_run
    item = w[per_run * 5 + 7]  # run 5, window 7
    assert item["x"].shape == (1800, 9) and item["run"] == 5
    assert item["end_s"] == w.time_s[7 * 600 + 1799]
    with h5py.File(ds.paths[0], "r") as f:
        z = f["observations/z"][5, 7 * 600:7 * 600 + 1800]
    assert np.allclose(item["x"].numpy() * w.scale["observations/z"], z, rtol=1e-6)
    onset, sensor = ds.labels["fault_time_s"][5], ds.labels["fault_sensor"][5]
    assert item["fault"] == float(sensor >= 0 and onset <= item["end_s"])
    assert item["sensor"] == (sensor if item["fault"] else -1)
    batch = next(iter(torch.utils.data.DataLoader(w, batch_size=4, num_workers=0)))
    assert batch["x"].shape == (4, 1800, 9)
    with pytest.raises(ValueError, match="inputs: observations/z, residuals are on different time grids"):
        WindowDataset(ds, inputs=("observations/z", "residuals"))


@pytest.mark.slow
def test_the_readme_learning_loop_runs_on_mini(mini, tmp_path):
    """The README's learning loop on the real mini splits (tests/test_readme.py runs it, and
    the drinseval command after it, on shrunk datasets): its predictions file is one the
    scorer accepts, for every run of the test split."""
    from drinsgen.evaluate.predictions import load_predictions
    blocks = re.findall(r"```(bash|python)\n(.*?)```", README.read_text(), flags=re.S)
    loop = next(body for lang, body in blocks if lang == "python" and "WindowDataset" in body)
    work = tmp_path / "work"
    work.mkdir()
    (work / "datasets").symlink_to(mini)
    r = subprocess.run([sys.executable, "-c", loop], cwd=work, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    ds = open_dataset(str(mini / "paper-test-mini"))
    pred = load_predictions(str(work / "evaluation/predictions/window_linear.npz"), ds)
    assert pred.record.name == "window_linear" and len(pred.record.verdicts.alarm) == ds.n_runs
