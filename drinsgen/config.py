"""From a (Hydra) configuration to validated run settings.

Keys, types and choices are checked by the schema (:mod:`drinsgen.schema`) when Hydra
composes; :func:`build_run_config` checks what types cannot say (ranges, a whole number of
steps, an onset inside the run), before any work starts, with a message that names the
field and what is allowed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field, replace

import torch

from .cli import unknown_key_message
from .detection.settings import (DETECTORS, IN_PASS, Chi2Settings, CusumSettings, DetectionSettings,
                                 GlrSettings)
from .estimation.diagnosis import DiagnosisSettings
from .estimation.filter import FilterSettings
from .implementation import Implementation, implementation
from .io.chunks import LEVELS as CHUNK_LEVELS
from .io.storage import StoreSettings
from .model.faults import FaultScenario
from .model.imu import ImuGrade
from .model.limits import require_positive
from .model.observation import ObservationNoise
from .model.realism import ErrorSources
from .model.rotation import RotationScheme, RotationSettings
from .model.scenario import InitialErrors, Scenario, SimSettings
from .model.sensors import sensor_index
from .model.trajectory import ShipMotion
from .schema import BENCHMARK_CHOICES, BenchmarkSchema, Config

DTYPES = {"float64": torch.float64, "float32": torch.float32}

#: keys that change how fast a dataset is made, not what it contains
PERFORMANCE_KEYS = ("batch_size", "threads", "output_dir", "progress", "dataset_name", "task")
#: the ``store`` fields that set only the HDF5 layout (filters and chunks), with the values
#: :meth:`RunConfig.data_hash` hashes for any of theirs: the defaults of 0.10.0, when the
#: layout left the hash, fixed since (0.10.0's deflate level 4 is no longer a default, nor
#: allowed), so that no later default of the layout moves a shipped manifest's hash
STORE_LAYOUT_DEFAULTS = {"compression": "gzip", "compression_level": 4,
                         "chunk_trajectories": 64, "chunk_samples": 256}

__all__ = ["RunConfig", "StoreSettings", "build_run_config", "PERFORMANCE_KEYS", "STORE_LAYOUT_DEFAULTS",
           "DTYPES"]


@dataclass(frozen=True)
class RunConfig:
    """Everything one run needs, built from the composed configuration by
    :func:`build_run_config` (the one place that reads it: no field has a default of its
    own, so none can differ from the one ``conf/`` and the schema declare)."""

    scenario: Scenario
    filter: FilterSettings
    diagnosis: DiagnosisSettings
    store: StoreSettings
    detection: DetectionSettings
    #: every detector of the pass, the configured filter's Bayes test first (no repeats)
    detectors: tuple
    n_trajectories: int
    shard: int
    batch_size: int
    device: str
    backend: str  # resolved: compiled | torch (drinsgen.backend)
    #: what each stage runs (backend × filter.form, resolved once)
    implementation: Implementation
    dtype: str
    fidelity: str
    output_dir: str
    threads: int
    progress: str
    task: str
    #: the canonical resolved configuration (every section complete, the backend, the
    #: filter's form and the thresholds resolved): stored in every shard, hashed by data_hash
    resolved: dict = field(compare=False)

    @property
    def torch_dtype(self) -> torch.dtype:
        return DTYPES[self.dtype]

    @property
    def indices(self) -> range:
        """Global trajectory indices of this shard: [shard·n, (shard+1)·n)."""
        return range(self.shard * self.n_trajectories, (self.shard + 1) * self.n_trajectories)

    def data_hash(self) -> str:
        """Hash of everything that defines the data (not the performance knobs, not the shard).

        Of the canonical configuration (:func:`_plain`: every section complete with its
        dataclass's defaults), so the same run hashes the same however it is spelled (a
        default written out or left to the dataclass, ``threshold=100`` or twelve 100.0s)."""
        from . import DATA_VERSION
        d = {k: v for k, v in self.resolved.items() if k not in PERFORMANCE_KEYS + ("shard",)}
        # the compiled kernels and the covariance form are what every dataset was made with
        # before these were keys (0.4.0, 0.8.0): they stay out of the hash, another backend
        # or the square-root form makes another dataset (its bits differ)
        if d.get("backend") == "compiled":
            del d["backend"]
        if (d.get("filter") or {}).get("form") == "covariance":
            d["filter"] = {k: v for k, v in d["filter"].items() if k != "form"}
        # how HDF5 lays out and compresses a shard's arrays changes no value (a manifest
        # digests the values, not the bytes): every layout hashes as the default one, so a
        # split written with store.compression=none (faster, larger) is the same dataset,
        # resumes the same and verifies against the same manifest
        if d.get("store"):
            d["store"] = {k: STORE_LAYOUT_DEFAULTS.get(k, v) for k, v in d["store"].items()}
        # the detectors of a pass and their settings, not the order they are listed in, nor
        # the settings of detectors that do not run, make the data
        d["detectors"] = sorted(set(d.get("detectors") or []))
        d["detection"] = {k: v for k, v in (d.get("detection") or {}).items() if k in d["detectors"]}
        # no unmodelled source on: the data of the paper's model, whatever their settings say
        if not (d.get("realism") or {}).get("sources"):
            d.pop("realism", None)
        if not d.get("benchmark"):  # not a named benchmark split
            d.pop("benchmark", None)
        d["_data_version"] = DATA_VERSION
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _section(cfg: dict, name: str, cls, drop=()):
    """Build dataclass ``cls`` from ``cfg[name]`` (lists as tuples); the schema has checked
    the keys and their types, and the fields a preset leaves out take ``cls``'s defaults."""
    return cls(**{k: tuple(v) if isinstance(v, list) else v
                  for k, v in (cfg.get(name) or {}).items() if k not in drop})


def _single_fault_keys(cfg: dict) -> None:
    """A single fault's keys (``faults.sensor=…``, …) set away from their defaults for
    faults of another mode would be ignored: refused instead, naming the field (a bad
    sensor name first)."""
    raw = cfg.get("faults")
    if not isinstance(raw, dict):
        return
    mode = raw["mode"]
    if mode == "single":
        return
    defaults = {f.name: f.default for f in dataclasses.fields(FaultScenario)}
    for key in ("sensor", "onset_s", "magnitude"):
        if raw[key] != defaults[key]:
            if key == "sensor":
                sensor_index(raw["sensor"], "faults.sensor")
            raise ValueError(f"faults.{key}: used only by a single fault, but these faults are "
                             f"mode {mode!r}; allowed: faults=single faults.{key}=…")


def _benchmark_keys(cfg: dict) -> None:
    """A benchmark tier needs its split and size, and a split or size needs a tier."""
    bench = {k: v for k, v in (cfg.get("benchmark") or {}).items() if v != "???" and k != "_given"}
    if not _named(bench) and not (cfg.get("benchmark") or {}).get("_given"):
        return
    for key, allowed in BENCHMARK_CHOICES.items():
        if key in bench and bench[key] not in allowed:
            raise ValueError(f"benchmark.{key}: {bench[key]!r}; allowed: {', '.join(allowed)}")
    missing = [k for k in ("name", "split", "size") if k not in bench]
    if missing:
        have = "benchmark=" + bench["name"] if "name" in bench else "no benchmark"
        raise ValueError(f"benchmark.{missing[0]}: not set ({have}); allowed: "
                         "benchmark=paper|sweep|realistic split=train|val|test size=mini|full|large")
    shards = bench["shards"]
    if not 0 <= cfg.get("shard", 0) < shards:
        raise ValueError(f"shard: {cfg.get('shard')}; allowed: 0 to {shards - 1} (a {bench['size']} "
                         f"split has {shards} shard{'s' * (shards > 1)}: shard='range(0,{shards})')")


def _named(bench: dict) -> bool:
    """Whether a benchmark section names a split: any key set but ``shards`` at its default."""
    return (any(k != "shards" for k in bench)
            or bench.get("shards", BenchmarkSchema.shards) != BenchmarkSchema.shards)


def _plain(cfg) -> dict:
    """The canonical configuration as plain data, checked against the schema (again for a
    composed config, where "+key=value" skips it; only here for a dict). Merged over the
    schema, every section is complete, each field a preset leaves out at its dataclass's
    default; choices become their names; the keys of no dataclass that nothing set
    (``???``) are left out, and so is the benchmark section of a run that names no split.
    ``build_run_config`` then resolves the backend, the filter's form and the thresholds
    into it: it is stored, and hashed, as the dataset's config."""
    from omegaconf import DictConfig, OmegaConf
    from omegaconf.errors import ConfigAttributeError, ConfigKeyError, OmegaConfBaseException
    if isinstance(cfg, DictConfig):
        try:
            cfg = OmegaConf.to_container(cfg, resolve=True)
        except OmegaConfBaseException as ex:
            # a split or size without a tier: its seed or name refers to the tier's
            if "benchmark." in str(ex):
                bench = OmegaConf.to_container(cfg.benchmark, resolve=False) if "benchmark" in cfg else {}
                _benchmark_keys({"benchmark": dict(bench, _given=True)})
            raise
    cfg = dict(cfg)
    cfg.pop("hydra", None)
    cfg.pop("experiment", None)
    try:  # "+imu.colour=red" gets past composition (appending skips the schema); not here
        cfg = OmegaConf.to_container(OmegaConf.merge(Config, cfg), resolve=True,
                                     enum_to_str=True)
    except (ConfigKeyError, ConfigAttributeError) as ex:
        raise ValueError(unknown_key_message(ex) or str(ex)) from ex

    def set_only(value):
        if isinstance(value, dict):
            return {k: set_only(v) for k, v in value.items() if v != "???"}
        if isinstance(value, list):
            return [set_only(v) for v in value]
        return value
    cfg = set_only(cfg)
    if not _named(cfg.get("benchmark", {})):
        cfg.pop("benchmark", None)
    unset = [f.name for f in dataclasses.fields(Config) if f.name not in cfg and f.name != "benchmark"]
    if unset:
        raise ValueError(f"{', '.join(unset)}: no value; set it in conf/config.yaml or on "
                         "the command line")
    return cfg


def build_run_config(cfg) -> RunConfig:
    """Validate a configuration (a composed DictConfig, or a dict) and build the run."""
    cfg = _plain(cfg)
    _single_fault_keys(cfg)
    _benchmark_keys(cfg)
    task, fidelity, dtype = cfg["task"], cfg["fidelity"], cfg["dtype"]
    device = cfg["device"]
    if device.split(":")[0] not in ("cpu", "cuda"):
        raise ValueError(f"device: {device!r}; allowed: cpu, cuda, cuda:N")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device: {device!r} was asked for but CUDA is not available here; "
                         "allowed: cpu")
    duration_h = cfg["duration_h"]
    require_positive("duration_h", duration_h)
    for key in ("n_trajectories", "batch_size"):
        require_positive(key, cfg[key])
    for key in ("shard", "seed", "threads"):  # threads=0: every core (or SLURM's CPUs)
        if cfg[key] < 0:
            raise ValueError(f"{key}: must be an integer >= 0, got {cfg[key]!r}")

    imu = _section(cfg, "imu", ImuGrade)
    imu.validate()
    rot = _section(cfg, "rotation", RotationSettings)
    scheme = RotationScheme.from_table(rot.name, list(rot.sequence), rot.rate_dps, rot.stop_s,
                                       rot.angle_deg, rot.outer_axis, rot.inner_axis)
    require_positive("rotation.offset_s", rot.offset_s, or_zero=True)
    motion = _section(cfg, "trajectory", ShipMotion)
    duration_s = float(duration_h) * 3600.0
    motion.validate(duration_s)
    faults = _section(cfg, "faults", FaultScenario)
    faults.validate(duration_s)
    realism = _section(cfg, "realism", ErrorSources)
    realism.validate()
    obs = _section(cfg, "observation", ObservationNoise, drop=("mounting_deg", "lever_arm_m"))
    obs.validate()
    mounting = tuple(cfg["observation"]["mounting_deg"])
    if len(mounting) != 3:
        raise ValueError(f"observation.mounting_deg: 3 angles (deg), got {mounting!r}")
    lever = tuple(cfg["observation"]["lever_arm_m"])
    if len(lever) != 3 or max(abs(a) for a in lever) > 500.0:
        raise ValueError(f"observation.lever_arm_m: 3 lengths (m, body axes, each within "
                         f"±500 m), got {lever!r}")
    initial = _section(cfg, "initial", InitialErrors)
    sim = _section(cfg, "sim", SimSettings)
    dt_s = sim.dt_s
    require_positive("sim.dt_s", dt_s)
    if abs(duration_s / dt_s - round(duration_s / dt_s)) > 1e-6:
        raise ValueError(f"duration_h: {duration_h} h is not a whole number of sim.dt_s steps")
    for key in ("substeps", "chunk_s", "vertical_damping_period_s", "imu_rate_hz"):
        require_positive(f"sim.{key}", getattr(sim, key))
    per_step = sim.imu_rate_hz * dt_s
    if fidelity == "strapdown" and (abs(per_step - round(per_step)) > 1e-9 or round(per_step) % 2):
        raise ValueError(f"sim.imu_rate_hz: {sim.imu_rate_hz:g}; allowed: an even number of IMU "
                         f"samples per sim.dt_s ({dt_s:g} s), e.g. 100, 200, 50")

    scenario = Scenario(duration_s=duration_s, dt_s=dt_s, substeps=sim.substeps,
                        chunk_s=sim.chunk_s,
                        vertical_damping_period_s=sim.vertical_damping_period_s,
                        motion=motion, rotation=scheme, offsets_s=(0.0, rot.offset_s),
                        mounting_deg=mounting, lever_arm_m=lever, imu=imu, faults=faults,
                        observation=obs, initial=initial, realism=realism, seed=cfg["seed"],
                        fidelity=fidelity,
                        imu_rate_hz=sim.imu_rate_hz)
    filt = _section(cfg, "filter", FilterSettings)
    filt.validate()
    # resolved here, once: the stages get the implementations of compiled or torch, the
    # filter its covariance or square-root form (RunConfig.data_hash says how the names
    # enter the hash)
    impl = implementation(cfg["backend"], device, filt.form, DTYPES[dtype])
    cfg["backend"] = backend = impl.backend
    filt = replace(filt, form=impl.form)
    cfg["filter"]["form"] = filt.form
    diag = _section(cfg, "diagnosis", DiagnosisSettings)
    diag.validate(dt_s)
    cfg["diagnosis"]["threshold"] = list(diag.threshold)  # one canonical form: 12 floats
    store = _section(cfg, "store", StoreSettings)
    if store.compression == "gzip" and store.compression_level not in CHUNK_LEVELS:
        raise ValueError(f"store.compression_level: {store.compression_level}; allowed: "
                         f"{', '.join(map(str, CHUNK_LEVELS))} (ISA-L's deflate levels)")
    for key in ("every_s", "z_every_s"):
        every = getattr(store, key)
        if every is not None and (every < dt_s or abs(every / dt_s - round(every / dt_s)) > 1e-9):
            raise ValueError(f"store.{key}: {every}; allowed: a whole multiple of "
                             f"sim.dt_s ({dt_s:g} s)")
    det = cfg.get("detection") or {}
    detection = DetectionSettings(chi2=Chi2Settings(**(det.get("chi2") or {})),
                                  cusum=CusumSettings(**(det.get("cusum") or {})),
                                  glr=GlrSettings(**(det.get("glr") or {})))
    detection.chi2.validate(dt_s)
    detection.cusum.validate(dt_s)
    detection.glr.validate(dt_s)
    detectors = [f"{filt.variant}_bayes"]
    for name in cfg.get("detectors") or []:
        if name not in IN_PASS:
            raise ValueError(f"detectors: {name!r}; allowed: {', '.join(IN_PASS)}"
                             + (f" ({name} runs over a stored dataset: drinsgen-detect)"
                                if name in DETECTORS else ""))
        if name not in detectors:
            detectors.append(name)
    return RunConfig(scenario=scenario, filter=filt, diagnosis=diag, store=store,
                     detection=detection, detectors=tuple(detectors),
                     n_trajectories=cfg["n_trajectories"], shard=cfg["shard"],
                     batch_size=cfg["batch_size"], device=device, backend=backend,
                     implementation=impl, dtype=dtype,
                     fidelity=fidelity, output_dir=cfg["output_dir"], threads=cfg["threads"],
                     progress=cfg["progress"], task=task, resolved=cfg)
