"""Bad input fails at start with the field and what is allowed."""

import re

import pytest
from conftest import compose_config, run_config
from hydra.errors import ConfigCompositionException, MissingConfigException


@pytest.mark.parametrize("overrides,match", [
    (["duration_h=-1"], "duration_h: -1.0; allowed: > 0"),
    (["benchmark=sweep", "split=test", "size=large", "shard=20"],
     r"shard: 20; allowed: 0 to 19 \(a large split has 20 shards: shard='range\(0,20\)'\)"),
    (["faults=single", "duration_h=2", "faults.onset_s=9000"], r"faults.onset_s: .*allowed: 0 <= onset_s"),
    (["faults=single", "faults.sensor=gyro3_x"], r"faults.sensor: unknown sensor 'gyro3_x'; allowed: gyro1_x"),
    (["faults=paper_mc", "duration_h=24"], r"faults.onset_window_h"),
    (["faults=paper_mc", "duration_h=72", "faults.sensor=acc1_x"],
     r"faults.sensor: used only by a single fault, but these faults are mode 'paper_mc'"),
    (["faults=paper_mc", "duration_h=72", "faults.sensor=gyro3_x"], r"faults.sensor: unknown sensor 'gyro3_x'"),
    (["benchmark.shards=3"], r"benchmark.name: not set \(no benchmark\)"),
    (["fidelity=strapdown", "sim.imu_rate_hz=75"], r"sim.imu_rate_hz: 75; allowed: an even number"),
    (["+imu.colour=red"], r"imu.colour: unknown key; allowed:"),  # "+" gets past composition
    (["+foo=1"], r"foo: unknown key; allowed: backend, batch_size,"),
    (["faults=cases", "duration_h=25", "faults.cases=[{sensor: acc1_x, magnitude: 1}]"],
     r"faults.cases\[0\]: needs exactly the keys sensor, magnitude, onset_s"),
    (["store.every_s=1.5"], "store.every_s"),
    (["store.compression_level=4"], r"store.compression_level: 4; allowed: 1, 2, 3 \(ISA-L's deflate levels\)"),
    (["trajectory.latitude_deg=89"], "trajectory.latitude_deg"),
    (["n_trajectories=0"], "n_trajectories"),
    (["faults=sweep", "faults.gyro_range_dph=[0.3,0.1]"], r"faults.gyro_range_dph: \[0.3, 0.1\]; allowed: 0 < low <= high"),
    (["faults=single", "faults.kind=noise", "faults.magnitude=0.5"], r"faults.magnitude: a noise fault .* allowed: >= 1"),
    (["realism=marine", "realism.flexure_damping=1.5"], r"realism.flexure_damping: 1.5; allowed: 0 < ζ < 1"),
    (["realism=marine", "realism.repeat_probability=0.7"], r"realism.repeat_probability: 0.7; allowed: 0 <= p < 0.5"),
])
def test_bad_values_name_the_field(overrides, match):
    with pytest.raises(ValueError, match=match):
        run_config(*overrides)


def _chain(e) -> str:
    """An exception's message with its causes', as Hydra prints them."""
    parts = []
    while e is not None:
        parts.append(str(e))
        e = e.__cause__
    return "\n".join(parts)


# the schema (drinsgen.schema) rejects these while Hydra composes, before build_run_config
@pytest.mark.parametrize("overrides,match", [
    (["dtype=float16"], r"Invalid value 'float16', expected one of \[float64, float32\]\n"
                        r"\s*full_key: dtype"),
    (["fidelity=hifi"], r"Invalid value 'hifi', expected one of \[error_state, strapdown\]\n"
                        r"\s*full_key: fidelity"),
    (["filter.variant=ukf"], r"Invalid value 'ukf', expected one of \[kf, stf, rnstf\]\n"
                             r"\s*full_key: filter.variant"),
    (["store.compression=zstd"], r"expected one of \[gzip, none\]\n"
                                 r"\s*full_key: store.compression"),
    (["rotation.outer_axis=w"], r"expected one of \[x, y, z\]\n\s*full_key: rotation.outer_axis"),
    (["n_trajectories=abc"], r"Value 'abc' of type 'str' could not be converted to Integer\n"
                             r"\s*full_key: n_trajectories"),
    (["imu.noise=maybe"], r"full_key: imu.noise"),
    (["imu.foo=1"], r"Key 'foo' not in 'ImuSchema'\n\s*full_key: imu.foo"),
    (["faults=sweep", "faults.kinds=[step,wobble]"], r"Invalid value 'wobble', expected one of \[step, ramp, sf_step"),
    (["realism.sources=[wind]"], r"Invalid value 'wind', expected one of \[scale_factor, misalignment"),
    (["realism.sources=[flexure,wind]"], r"expected one of \[scale_factor.*\n\s*full_key: realism.sources\[1\]"),
    (["trajectory.kind=drifting"], r"expected one of \[moored, cruise\]\n\s*full_key: trajectory.kind"),
    (["faults.mode=all"], r"full_key: faults.mode"),
    (["faults.kind=wobble"], r"full_key: faults.kind"),
    (["faults.sign=negative"], r"expected one of \[positive, random\]\n\s*full_key: faults.sign"),
    (["faults.assignment=cyclic"], r"expected one of \[balanced, random\]\n\s*full_key: faults.assignment"),
])
def test_schema_rejects_at_compose_time(overrides, match):
    with pytest.raises(ConfigCompositionException) as e:
        compose_config(*overrides)
    assert re.search(match, _chain(e.value)), _chain(e.value)


def test_schema_checks_plain_dicts_too():
    from drinsgen.config import build_run_config
    from omegaconf import OmegaConf
    cfg = OmegaConf.to_container(compose_config("progress=off"), resolve=False)
    cfg["output_dir"] = "/tmp/unused"
    assert build_run_config(cfg).data_hash() == run_config().data_hash()
    with pytest.raises(ValueError, match=r"sim.foo: unknown key; allowed: chunk_s, dt_s"):
        build_run_config({**cfg, "sim": {**cfg["sim"], "foo": 1}})
    with pytest.raises(ValueError, match=r"expected one of \[float64, float32\]"):
        build_run_config({**cfg, "dtype": "float16"})


def test_unknown_preset_lists_the_allowed_ones():
    with pytest.raises((MissingConfigException, ConfigCompositionException)) as e:
        compose_config("imu=navy_grade")
    assert "imu" in str(e.value) and "paper" in str(e.value) and "marine_fog" in str(e.value)


@pytest.mark.parametrize("experiment", ["paper_table2", "paper_fig5", "fault_free", "quick"])
def test_every_experiment_composes_and_validates(experiment):
    rc = run_config(f"experiment={experiment}")
    assert rc.n_trajectories > 0


def test_performance_knobs_do_not_change_the_data_hash():
    a = run_config("batch_size=7", "threads=1")
    b = run_config("batch_size=512")
    c = run_config("seed=3")
    assert a.data_hash() == b.data_hash() != c.data_hash()


def test_the_hdf5_layout_does_not_change_the_data_hash():
    """Compression and chunks change the bytes of a shard, not its values: the same dataset;
    what is stored (its intervals, its reduction, the truth) is another."""
    layouts = [run_config("store.compression=none"), run_config("store.compression_level=3"),
               run_config("store.compression=none", "store.compression_level=7"),
               run_config("store.compression_level=2", "store.chunk_trajectories=8",
                          "store.chunk_samples=32")]
    assert {rc.data_hash() for rc in layouts} == {run_config().data_hash()}
    for other in ("store.every_s=10", "store.z_every_s=1", "store.reduce=mean", "store.truth=true"):
        assert run_config(other).data_hash() != run_config().data_hash(), other


@pytest.mark.parametrize("experiment", ["paper_table2", "paper_fig5", "fault_free", "observability", "quick"])
def test_cfg_job_prints_the_resolved_config(experiment):
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-m", "drinsgen", f"experiment={experiment}", "--cfg", "job"],
                         capture_output=True, text=True, check=True, timeout=120)
    assert "n_trajectories:" in out.stdout and "faults:" in out.stdout


def test_evaluate_config_has_a_schema_too():
    import drinsgen.evaluate.app  # noqa: F401  (registers evaluate_schema)
    from drinsgen.conf import CONFIG_DIR
    from hydra import compose, initialize_config_dir
    with initialize_config_dir(CONFIG_DIR, version_base="1.3"):
        assert compose("evaluate", overrides=["dataset=/x"]).traces.name == "summary"
        with pytest.raises(ConfigCompositionException) as e:
            compose("evaluate", overrides=["dataset=/x", "traces=all"])
    assert re.search(r"expected one of \[summary, per_run\]\n\s*full_key: traces", _chain(e.value))


def test_the_data_hash_is_stable_and_ignores_a_compiled_backend():
    """A dataset can be resumed or extended by a later release of the same data version: the
    hashes below are those of the canonical configuration (every section complete with its
    dataclass's defaults, the thresholds as 12 floats), computed with this release for data
    version 8; 0.10.0 hashed what the presets spelled out (0e44dc2cb23883dc and
    b27ad328bc2258cf for the same data).  The realism settings enter only when a source is
    on.  A compiled run's hash leaves the backend out (0.4.0's datasets, made before it was
    a key, kept theirs until data version 5); another backend computes other bits, so it is
    another dataset."""
    assert run_config().data_hash() == "64441e8a60ebabfb"
    assert run_config("experiment=paper_table2").data_hash() == "6d6ddcabb8267c4d"
    assert run_config("backend=torch").data_hash() != run_config().data_hash()
    assert run_config("realism=marine", "realism.sources=[]").data_hash() == run_config().data_hash()
    assert run_config("realism=marine").data_hash() != run_config().data_hash()
    # the detectors that run, not their order, and only the settings of those that run
    assert (run_config("detectors=[chi2,cusum]").data_hash()
            == run_config("detectors=[cusum,chi2]").data_hash() != run_config().data_hash())
    assert run_config("detection.chi2.window_s=60").data_hash() == run_config().data_hash()
    assert (run_config("detectors=[chi2]", "detection.chi2.window_s=60").data_hash()
            != run_config("detectors=[chi2]").data_hash())


@pytest.mark.parametrize("spelling", [
    ["diagnosis.threshold=100"], ["diagnosis.threshold=[100]"], [f"diagnosis.threshold=[{','.join(['100.0'] * 12)}]"],
    ["filter.forgetting=0.95", "filter.variant=rnstf"], ["sim.dt_s=1", "sim.substeps=4"],
    ["store.z_reduce=null", "store.every_s=60"], ["faults.fault_fraction=0.75"], ["imu=paper", "imu.noise=true"],
    ["detection.glr.window_s=1800"], ["benchmark.shards=1"], ["observation.lever_arm_m=[0,0,0]"],
])
def test_the_same_configuration_hashes_the_same_however_it_is_spelled(spelling):
    """A default written out (as an int, one threshold for twelve, a list for a tuple) is
    the configuration left to the dataclass: the same canonical config, the same hash."""
    rc = run_config(*spelling)
    assert rc.resolved == run_config().resolved
    assert rc.data_hash() == run_config().data_hash()


def test_the_resolved_config_is_every_section_complete():
    """The stored config holds every field of every section's dataclass, at its default
    where the presets leave it out, whatever the presets say (here: none of them)."""
    import dataclasses

    from drinsgen.config import _plain, build_run_config
    from drinsgen.estimation.diagnosis import DiagnosisSettings
    from drinsgen.estimation.filter import FilterSettings
    from drinsgen.io.storage import StoreSettings
    from drinsgen.model.faults import FaultScenario
    from omegaconf import OmegaConf
    cfg = OmegaConf.to_container(compose_config("progress=off"), resolve=False)
    cfg["output_dir"] = "/tmp/unused"
    # every section left out but what the default run's presets change (faults=demo,
    # rotation=sixteen): the rest is its dataclass's default
    bare = {k: v for k, v in cfg.items() if not isinstance(v, dict)}
    bare["faults"] = {"mode": "paper_mc", "onset_window_h": [1.0, 2.0], "fault_fraction": 0.75}
    bare["rotation"] = {k: cfg["rotation"][k] for k in ("name", "sequence")}
    assert build_run_config(bare).data_hash() == run_config().data_hash()
    resolved = _plain(bare)
    for name, cls in (("filter", FilterSettings), ("store", StoreSettings),
                      ("faults", FaultScenario), ("diagnosis", DiagnosisSettings)):
        assert set(resolved[name]) == {f.name for f in dataclasses.fields(cls)}, name
        built = cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in resolved[name].items()})
        assert built == (cls() if name != "faults" else
                         cls(mode="paper_mc", onset_window_h=(1.0, 2.0), fault_fraction=0.75)), name
    assert "benchmark" not in resolved  # no named split: no benchmark section
    assert run_config().resolved["diagnosis"]["threshold"] == [100.0] * 12


def test_a_threshold_is_one_value_or_twelve():
    rc = run_config("diagnosis.threshold=[1,2,3,4,5,6,7,8,9,10,11,12]")
    assert rc.diagnosis.threshold == tuple(float(i) for i in range(1, 13))
    assert run_config("diagnosis.threshold=50").resolved["diagnosis"]["threshold"] == [50.0] * 12
    for bad in ("abc", "[1,2]", "-5", "[]"):
        with pytest.raises(ValueError, match="diagnosis.threshold: one positive number or 12"):
            run_config(f"diagnosis.threshold={bad}")


def test_a_large_split_is_twenty_shards_of_a_hundred_runs_with_the_observations_as_means():
    """``size=large``: shard 19 holds runs 1900-1999 of 72 h; the series stored as in
    ``full``, the observations as 10 s means; a dataset of its own (another config hash)."""
    large = run_config("benchmark=realistic", "split=test", "size=large", "shard=19")
    full = run_config("benchmark=realistic", "split=test", "size=full")
    assert large.indices == range(1900, 2000) and large.scenario.duration_s == full.scenario.duration_s
    assert (large.store.every_s, large.store.reduce) == (full.store.every_s, full.store.reduce)
    assert (large.store.z_every_s, large.store.z_reduce) == (10.0, "mean")
    assert (full.store.z_every_s, full.store.z_reduce) == (1.0, None)
    assert large.data_hash() != full.data_hash()
    # the tier's detectors and the GLR test, which needs the innovations at every step
    assert list(large.detectors) == [*full.detectors, "glr"]
