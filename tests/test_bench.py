"""The benchmark's measurement: repeated timings keep the least, and a worker's options
reach it (the speeds themselves are measured by ``python -m drinsgen.bench``, not here)."""

import json
import time

import numpy as np
import pytest
import torch

from drinsgen import bench


def _recorded_spawn(monkeypatch, result):
    """Replace the benchmark's subprocess with ``result(kind)``; returns the list of the
    (kind, B, dtype, duration_s) it is asked for, in order."""
    asked = []

    def spawn(kind, B, dtype, duration_s):
        asked.append((kind, B, dtype, duration_s))
        return result(kind)
    monkeypatch.setattr(bench, "_spawn", spawn)
    return asked


def test_timed_keeps_the_least_of_the_repeats():
    """A busy machine only ever adds time: of a slow and a fast run, the fast one is the
    measurement, and each repeat gets a fresh run from ``prepare``."""
    naps = iter([0.05, 0.0, 0.05])
    prepared = []

    def prepare():
        nap = next(naps)
        prepared.append(nap)
        return lambda: time.sleep(nap)
    t = bench._timed(prepare, 3)
    assert prepared == [0.05, 0.0, 0.05]
    assert len(t["seconds_all"]) == 3
    assert t["seconds"] == min(t["seconds_all"]) < 0.05 <= max(t["seconds_all"])
    assert t["cpu_seconds"] < 0.05  # sleeping costs no processor time


def test_worker_repeats_on_the_threads_asked(capsys, monkeypatch):
    from drinsgen import backend
    threads = torch.get_num_threads()
    monkeypatch.setattr(backend, "_kernel_threads", None)  # restored after the test
    try:
        assert bench.main(["--worker", "filter", "4", "float64", "20", "--repeats", "2",
                           "--threads", "1"]) == 0
        assert torch.get_num_threads() == 1 and backend.kernel_threads() == 1
    finally:
        torch.set_num_threads(threads)
    r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(r["seconds_all"]) == 2 and r["seconds"] == min(r["seconds_all"])
    assert r["rate"] == pytest.approx(4 * 20 / r["seconds"])


def test_bad_options_are_refused_before_any_work(capsys):
    with pytest.raises(SystemExit):
        bench.main(["--forms", "--repeats", "0"])
    assert "--repeats must be >= 1 (got 0)" in capsys.readouterr().err


def test_the_floor_adds_the_tier_stages_scaled_to_its_full_split(tmp_path, monkeypatch, capsys):
    """``--floor`` runs each stage of the realistic tier in its own configuration and adds
    their times for its full split: a stage at r trajectory-steps/s takes 160·72·3600 / r s."""
    rates = {"filter@realistic_tier": 1.0e6, "filter@realistic_tier_stf": 1.2e6,
             "filter@realistic_tier_kf": 4.0e6, "truth@realistic_tier": 1.6e6}
    asked = _recorded_spawn(monkeypatch, lambda kind: {"rate": rates[kind]})
    out = tmp_path / "floor.json"
    assert bench.main(["--floor", "--json", str(out)]) == 0
    assert sorted(set(asked)) == sorted((k, 160, "float64", 21600.0) for k in rates)
    assert len(asked) == 8  # every stage twice
    r = json.loads(out.read_text())
    steps = 160 * 259200
    assert r["sums_s"] == pytest.approx([sum(steps / v for v in rates.values())] * 2)
    assert "the four stages alone, 112.3 s" in capsys.readouterr().out
    # each variant is the tier's configuration with one filter variant of its pass
    tier = bench.VARIANTS["realistic_tier"]
    assert bench.VARIANTS["realistic_tier_stf"] == tier + ("filter.variant=stf",)
    assert bench.VARIANTS["realistic_tier_kf"] == tier + ("filter.variant=kf",)


def test_tiers_only_runs_the_tiers_named(tmp_path, monkeypatch, capsys):
    """``--tiers --only realistic --full`` runs the realistic tier's mini and full commands,
    twice each, after its warm-up, and no other tier's; an unknown tier is refused."""
    asked = []

    def run(tier, size, threads=0, busy=False, extra=()):
        asked.append((tier, size, bool(extra)))
        return {"seconds": 1.0, "cpu_seconds": 1.0, "rate": 1.0, "load_before": (0.0, 0.0, 0.0)}
    monkeypatch.setattr(bench, "tier_run", run)
    out = tmp_path / "tiers.json"
    assert bench.main(["--tiers", "--full", "--only", "realistic", "--json", str(out)]) == 0
    assert asked == [("realistic", "mini", True)] + [("realistic", "mini", False)] * 2 \
        + [("realistic", "full", False)] * 2
    assert len(json.loads(out.read_text())["runs"]) == 4
    with pytest.raises(SystemExit):
        bench.main(["--tiers", "--only", "realistic,harbour"])
    assert "--only: harbour: the tiers are paper, sweep, realistic" in capsys.readouterr().err


def test_a_failed_stage_leaves_no_sum_and_fails_the_command(tmp_path, monkeypatch, capsys):
    """A stage whose worker failed gives no sum for its round (never a number, never NaN in
    the JSON) and the command exits 1 after writing what it measured."""
    def spawn(kind, B, dtype, duration_s):
        return {"error": "MemoryError"} if kind == "truth@realistic_tier" else {"rate": 1.0e6}
    monkeypatch.setattr(bench, "_spawn", spawn)
    out = tmp_path / "floor.json"
    assert bench.main(["--floor", "--json", str(out)]) == 1
    r = json.loads(out.read_text(), parse_constant=lambda c: pytest.fail(f"non-standard JSON {c}"))
    assert r["sums_s"] == [None, None]
    printed = capsys.readouterr()
    assert "truth failed: MemoryError" in printed.out and "the four stages alone" not in printed.out
    assert "2 measurement(s) failed" in printed.err


def test_the_quick_benchmark_fails_when_a_measurement_failed(tmp_path, monkeypatch, capsys):
    """The default mode writes every rate it got, and exits 1 when a worker failed, counting
    the strapdown truth's, which it keeps outside its runs."""
    def spawn(kind, B, dtype, duration_s):
        if kind in ("truth", "strapdown"):
            return {"error": "MemoryError"}
        return {"rate": 1.0e5, "peak_rss_mb": 1.0, "trajectory_hours_per_minute": 1.0}
    monkeypatch.setattr(bench, "_spawn", spawn)
    monkeypatch.setattr(bench, "gemm_gflops", lambda dtype: 1.0)
    out = tmp_path / "quick.json"
    assert bench.main(["--batches", "100", "--dtypes", "float64", "--json", str(out)]) == 1
    printed = capsys.readouterr()
    assert "truth failed: MemoryError" in printed.out and "strapdown B=100 failed" in printed.out
    assert "2 measurement(s) failed" in printed.err
    runs = json.loads(out.read_text())["runs"]
    assert [r["kind"] for r in runs if "rate" in r] == ["filterpy", "pipeline", "filter", "dense"]


def test_the_floor_times_the_realistic_tier_in_its_own_configuration(tmp_path):
    """The stages ``--floor`` times run the tier's own motion, error sources, sensors,
    rotation, observations and filter; what differs is the run's length, seed, fault onsets,
    Λ (ones: the same arithmetic), detectors, storage and the split's name, none of which
    changes a stage's cost per step; the filters timed are those of the tier's pass, and
    the split's trajectory-steps those the sum is scaled to."""
    from hydra import compose, initialize_config_dir

    from drinsgen.conf import CONFIG_DIR
    from drinsgen.config import build_run_config
    from drinsgen.pipeline import filter_variants
    stage = bench._config(160, "float64", 21600.0, str(tmp_path / "b"), (), "realistic_tier").resolved
    with initialize_config_dir(CONFIG_DIR, version_base="1.3"):
        tier_rc = build_run_config(compose("config", overrides=[
            "benchmark=realistic", "split=val", "size=full", f"output_dir={tmp_path / 't'}"]))
    tier = tier_rc.resolved
    assert tier_rc.n_trajectories * tier_rc.scenario.n_steps == bench.TIER_FULL_STEPS
    timed = {stage["filter"]["variant"]} | {
        bench._config(16, "float64", 60.0, str(tmp_path / v), (), v).filter.variant
        for v in ("realistic_tier_stf", "realistic_tier_kf")}
    assert timed == set(filter_variants(tier_rc)) == {"rnstf", "stf", "kf"}
    differ = {k for k in tier if stage.get(k) != tier[k]}
    assert differ <= {"benchmark", "duration_h", "seed", "faults", "filter", "detectors", "store", "progress",
                      "output_dir", "dataset_name"}
    assert {"realism", "trajectory", "imu", "rotation", "observation"} <= set(tier) - differ
    assert stage["n_trajectories"] == tier["n_trajectories"] == 160
    for section, allowed in (("faults", {"onset_window_h"}), ("filter", {"normalisation"})):
        assert {k for k in tier[section] if stage[section][k] != tier[section][k]} <= allowed


def test_the_nominal_model_alone_is_timed_as_a_run_forms_it(capsys, monkeypatch):
    """``nominal`` forms every chunk of the run anew at every repeat (none read from an
    earlier model's kept chunks), Φ by the run's kernel; ``nominal_reference`` by the eager
    reference; the rate is per trajectory-step of the batch the model serves."""
    from drinsgen.estimation.transition import joint_transitions_compiled
    from drinsgen.model import nominal
    from drinsgen.model.error_model import joint_transitions
    formed, used = [], []
    step_inputs, chunk = nominal.NominalModel._step_inputs, nominal.NominalModel.chunk
    monkeypatch.setattr(nominal.NominalModel, "_step_inputs",
                        lambda self, k0, n: formed.append((k0, n)) or step_inputs(self, k0, n))
    monkeypatch.setattr(nominal.NominalModel, "chunk",
                        lambda self, k0, n: used.append(self.transitions) or chunk(self, k0, n))
    from drinsgen import backend
    monkeypatch.setattr(backend, "_kernel_threads", None)  # the worker sets the thread policy
    threads = torch.get_num_threads()
    for kind, transitions in (("nominal", joint_transitions_compiled),
                              ("nominal_reference@realistic_tier", joint_transitions)):
        formed.clear()
        used.clear()
        try:
            assert bench.main(["--worker", kind, "16", "float64", "900", "--repeats", "2"]) == 0
        finally:
            torch.set_num_threads(threads)
        r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert len(r["seconds_all"]) == 2
        assert r["rate"] == pytest.approx(16 * 900 / r["seconds"])
        # the warm-up's two steps, then the run's three chunks of 300 s at each repeat
        assert formed == [(0, 2)] + [(0, 300), (300, 300), (600, 300)] * 2
        assert used and all(t is transitions for t in used)


def test_nominal_compares_the_kernel_with_the_reference_in_both_motions(tmp_path, monkeypatch, capsys):
    """``--nominal``: eager then compiled, moored then cruising, twice, B = 160 over 6 h."""
    asked = _recorded_spawn(monkeypatch, lambda kind: {
        "rate": 2.0e6 if kind.startswith("nominal_reference") else 3.0e6, "seconds": 1.0})
    out = tmp_path / "nominal.json"
    assert bench.main(["--nominal", "--json", str(out)]) == 0
    kinds = ["nominal_reference", "nominal", "nominal_reference@realistic_tier", "nominal@realistic_tier"]
    assert asked == [(k, 160, "float64", 21600.0) for k in kinds] * 2
    assert len(json.loads(out.read_text())["runs"]) == 8
    assert "compiled: 3000000 (1.50×)" in capsys.readouterr().out


def test_the_writer_and_hdf5s_own_deflate_write_the_same_values_in_the_same_layout(tmp_path, monkeypatch, capsys):
    """``writer`` (the shard writer, ISA-L) and ``writer_hdf5`` (HDF5's zlib at 4, the
    reference) are given the same slices: the two files hold the same datasets, chunks and
    values, and differ only in the deflate level on record."""
    import contextlib

    import h5py
    folders = iter([tmp_path / "isal", tmp_path / "hdf5"])

    @contextlib.contextmanager
    def kept(*args, **kwargs):
        folder = next(folders)
        folder.mkdir()
        yield str(folder)
    monkeypatch.setattr(bench.tempfile, "TemporaryDirectory", kept)
    for kind in ("writer@z_every_step", "writer_hdf5@z_every_step"):
        assert bench.main(["--worker", kind, "20", "float64", "1200"]) == 0
        r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert r["rate"] == pytest.approx(20 * 1200 / r["seconds"]) and r["bytes"] > 0
    with h5py.File(tmp_path / "isal" / "writer-0.h5.partial", "r") as a, \
            h5py.File(tmp_path / "hdf5" / "writer-0.h5", "r") as b:
        names = [n for n in ("observations/z", "residuals", "innovation/nis", "diagnosis/d") if n in b]
        assert len(names) == 4 and a["observations/z"].shape == (20, 1200, 9)
        for n in names:
            assert (a[n].shape, a[n].chunks) == (b[n].shape, b[n].chunks), n
            assert np.array_equal(a[n][...], b[n][...]) and np.abs(a[n][...]).min() > 0, n
            assert (a[n].compression_opts, b[n].compression_opts) == (1, 4)


def test_storage_compares_the_writer_with_hdf5s_deflate_and_with_none(tmp_path, monkeypatch, capsys):
    """``--storage``: HDF5's deflate, then the writer, then the writer uncompressed, twice,
    B = 160 over 6 h with the realistic tier's observations at 1 s."""
    asked = _recorded_spawn(monkeypatch, lambda kind: {
        "rate": 1.0e6 if kind.startswith("writer_hdf5") else 8.0e6, "seconds": 1.0, "bytes": 2e6})
    out = tmp_path / "storage.json"
    assert bench.main(["--storage", "--json", str(out)]) == 0
    kinds = ["writer_hdf5@z_every_step", "writer@z_every_step", "writer@z_every_step_none"]
    assert asked == [(k, 160, "float64", 21600.0) for k in kinds] * 2
    assert [r["kind"] for r in json.loads(out.read_text())["runs"]][:3] == ["writer_hdf5", "writer", "writer none"]
    assert "writer@z_every_step: 8000000 (8.00×)" in capsys.readouterr().out


def test_ahead_compares_the_tier_pass_with_its_truth_ahead_and_on_the_filters_thread(
        tmp_path, monkeypatch, capsys):
    """``--ahead``: the pipeline in the realistic tier's pass, its truth on the filters'
    thread and one chunk ahead, twice, the first of each pair taking turns, B = 160 over
    6 h; the pass runs the tier's filters and stores z at the filter rate, as the tier does."""
    from drinsgen.pipeline import filter_variants
    asked = _recorded_spawn(monkeypatch, lambda kind: {
        "rate": 1.0e5 if kind.startswith("pipeline_serial") else 1.1e5, "seconds": 1.0})
    out = tmp_path / "ahead.json"
    assert bench.main(["--ahead", "--json", str(out)]) == 0
    order = ["pipeline_serial", "pipeline", "pipeline", "pipeline_serial"]
    assert asked == [(k + bench.TIER_PASS, 160, "float64", 21600.0) for k in order]
    assert [r["kind"] for r in json.loads(out.read_text())["runs"]] == order
    assert "truth one chunk ahead: 110000 (1.10×)" in capsys.readouterr().out
    kind, *detectors = bench.TIER_PASS.partition("@")[0].split("+")
    rc = bench._config(160, "float64", 21600.0, str(tmp_path / "p"), detectors, bench.TIER_PASS.split("@")[1])
    assert set(filter_variants(rc)) == {"rnstf", "stf", "kf"} and rc.store.z_every_s == 1.0


def test_the_serial_pipeline_worker_turns_the_truth_ahead_off(monkeypatch, capsys):
    """``pipeline_serial`` runs the pass with ``TRUTH_AHEAD`` off, ``pipeline`` with it on."""
    import numba

    import drinsgen.pipeline as pipeline
    from drinsgen import backend
    # restored after the test: the flag, the threads the worker sets
    monkeypatch.setattr(pipeline, "TRUTH_AHEAD", pipeline.TRUTH_AHEAD)
    monkeypatch.setattr(backend, "_kernel_threads", None)
    threads = torch.get_num_threads(), numba.get_num_threads()
    seen = []
    monkeypatch.setattr(pipeline, "run_shard", lambda rc: seen.append(pipeline.TRUTH_AHEAD))
    try:
        for kind in ("pipeline_serial", "pipeline"):
            bench.worker(kind, 2, "float64", 60.0, threads=1)
    finally:
        torch.set_num_threads(threads[0])
        numba.set_num_threads(threads[1])
    assert seen == [False, False, True, True]  # the warm-up run, then the timed one
