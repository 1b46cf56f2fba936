"""From a (Hydra) configuration to validated run settings.

Every section is checked before any work starts: unknown keys, unknown presets and values
out of range fail with a message that names the field and what is allowed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field

import torch

from .backend import resolve_backend
from .estimation.diagnosis import DiagnosisSettings
from .estimation.filter import FilterSettings
from .model.faults import FaultScenario
from .model.imu import ImuGrade
from .model.observation import ObservationNoise
from .model.rotation import RotationScheme
from .model.scenario import InitialErrors, Scenario
from .model.sensors import sensor_index
from .model.trajectory import ShipMotion

FIDELITIES = ("error_state", "strapdown")
TASKS = ("generate", "observability")
DTYPES = {"float64": torch.float64, "float32": torch.float32}

#: keys that change how fast a dataset is made, not what it contains
PERFORMANCE_KEYS = ("batch_size", "threads", "output_dir", "progress", "dataset_name", "task")


@dataclass(frozen=True)
class StoreSettings:
    every_s: float = 60.0
    truth: bool = False
    compression: str = "gzip"
    compression_level: int = 4
    chunk_trajectories: int = 64
    chunk_samples: int = 256


@dataclass(frozen=True)
class RunConfig:
    scenario: Scenario
    filter: FilterSettings
    diagnosis: DiagnosisSettings
    store: StoreSettings = field(default_factory=StoreSettings)
    n_trajectories: int = 24
    shard: int = 0
    batch_size: int = 512
    device: str = "cpu"
    backend: str = "compiled"  # resolved: compiled | torch (drinsgen.backend)
    dtype: str = "float64"
    fidelity: str = "error_state"
    output_dir: str = "datasets/default"
    threads: int = 0
    progress: str = "auto"
    task: str = "generate"
    resolved: dict = field(default_factory=dict, compare=False)

    @property
    def torch_dtype(self) -> torch.dtype:
        return DTYPES[self.dtype]

    @property
    def indices(self) -> range:
        """Global trajectory indices of this shard: [shard·n, (shard+1)·n)."""
        return range(self.shard * self.n_trajectories, (self.shard + 1) * self.n_trajectories)

    def data_hash(self) -> str:
        """Hash of everything that defines the data (not the performance knobs, not the shard)."""
        from . import DATA_VERSION
        d = {k: v for k, v in self.resolved.items() if k not in PERFORMANCE_KEYS + ("shard",)}
        d["_data_version"] = DATA_VERSION
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _section(cfg: dict, name: str, cls, drop=()):
    """Build dataclass ``cls`` from ``cfg[name]``, refusing unknown keys."""
    raw = dict(cfg.get(name) or {})
    for k in drop:
        raw.pop(k, None)
    allowed = {f.name for f in dataclasses.fields(cls)}
    out = {}
    for key, value in raw.items():
        if key not in allowed:
            raise ValueError(f"{name}.{key}: unknown key; allowed: {', '.join(sorted(allowed))}")
        out[key] = tuple(value) if isinstance(value, list) else value
    return cls(**out)


def _positive(value, name, integer=False):
    if integer and (not isinstance(value, int) or isinstance(value, bool)):
        raise ValueError(f"{name}: must be a positive integer, got {value!r}")
    if not value > 0:
        raise ValueError(f"{name}: must be > 0, got {value!r}")


def _single_fault_keys(cfg: dict) -> None:
    """Every faults preset has the keys of ``faults=single`` (null where unused), so that
    ``faults.sensor=…`` reaches this check instead of Hydra's "not in struct": the nulls are
    dropped (the data hash stays what it was) and a single-fault key set for another mode is
    refused, naming the field."""
    raw = cfg.get("faults")
    if not isinstance(raw, dict):
        return
    raw = {k: v for k, v in raw.items() if v is not None}
    cfg["faults"] = raw
    mode = raw.get("mode", "none")
    if mode == "single":
        return
    for key in ("sensor", "onset_s", "magnitude"):
        if key in raw:
            if key == "sensor":
                sensor_index(raw["sensor"], "faults.sensor")
            raise ValueError(f"faults.{key}: used only by a single fault, but these faults are "
                             f"mode {mode!r}; allowed: faults=single faults.{key}=…")


def build_run_config(cfg) -> RunConfig:
    """Validate a resolved configuration (a dict or an OmegaConf DictConfig)."""
    try:
        from omegaconf import DictConfig, OmegaConf
        if isinstance(cfg, DictConfig):
            cfg = OmegaConf.to_container(cfg, resolve=True)
    except ImportError:  # pragma: no cover
        pass
    cfg = dict(cfg)
    cfg.pop("hydra", None)
    cfg.pop("experiment", None)
    known = {"imu", "rotation", "trajectory", "faults", "filter", "diagnosis", "store",
             "observation", "initial", "sim", "n_trajectories", "duration_h", "seed", "shard",
             "batch_size", "device", "backend", "dtype", "fidelity", "output_dir", "threads", "progress",
             "dataset_name", "name", "task"}
    for key in cfg:
        if key not in known:
            raise ValueError(f"{key}: unknown top-level key; allowed: {', '.join(sorted(known))}")

    task = cfg.get("task", "generate")
    if task not in TASKS:
        raise ValueError(f"task: {task!r}; allowed: {', '.join(TASKS)}")
    fidelity = cfg.get("fidelity", "error_state")
    if fidelity not in FIDELITIES:
        raise ValueError(f"fidelity: {fidelity!r}; allowed: {', '.join(FIDELITIES)}")
    dtype = cfg.get("dtype", "float64")
    if dtype not in DTYPES:
        raise ValueError(f"dtype: {dtype!r}; allowed: {', '.join(DTYPES)}")
    device = str(cfg.get("device", "cpu"))
    if device.split(":")[0] not in ("cpu", "cuda"):
        raise ValueError(f"device: {device!r}; allowed: cpu, cuda, cuda:N")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device: {device!r} was asked for but CUDA is not available here; "
                         "allowed: cpu")
    # resolved here, once: the stages get compiled or torch, and the data hash the resolved name
    backend = resolve_backend(str(cfg.get("backend", "auto")), device)
    cfg["backend"] = backend
    duration_h = cfg.get("duration_h", 72.0)
    if not isinstance(duration_h, (int, float)) or duration_h <= 0:
        raise ValueError(f"duration_h: must be > 0, got {duration_h!r}")
    for key in ("n_trajectories", "batch_size"):
        _positive(cfg.get(key, 1), key, integer=True)
    shard = cfg.get("shard", 0)
    if not isinstance(shard, int) or shard < 0:
        raise ValueError(f"shard: must be an integer >= 0, got {shard!r}")
    seed = cfg.get("seed", 0)
    if not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")

    imu = _section(cfg, "imu", ImuGrade)
    imu.validate()
    rot = dict(cfg.get("rotation") or {})
    allowed_rot = {"name", "sequence", "rate_dps", "stop_s", "angle_deg", "outer_axis",
                   "inner_axis", "offset_s"}
    for key in rot:
        if key not in allowed_rot:
            raise ValueError(f"rotation.{key}: unknown key; allowed: {', '.join(sorted(allowed_rot))}")
    scheme = RotationScheme.from_table(
        rot.get("name", "custom"), list(rot.get("sequence", [])), float(rot.get("rate_dps", 10.0)),
        float(rot.get("stop_s", 60.0)), float(rot.get("angle_deg", 180.0)),
        str(rot.get("outer_axis", "x")), str(rot.get("inner_axis", "z")))
    offset = float(rot.get("offset_s", 120.0))
    motion = _section(cfg, "trajectory", ShipMotion)
    duration_s = float(duration_h) * 3600.0
    motion.validate(duration_s)
    _single_fault_keys(cfg)
    faults = _section(cfg, "faults", FaultScenario)
    faults.validate(duration_s)
    obs = _section(cfg, "observation", ObservationNoise, drop=("mounting_deg", "lever_arm_m"))
    obs.validate()
    obs_raw = dict(cfg.get("observation") or {})
    mounting = tuple(float(a) for a in obs_raw.get("mounting_deg", (0.0, 0.0, 0.0)))
    if len(mounting) != 3:
        raise ValueError(f"observation.mounting_deg: 3 angles (deg), got {mounting!r}")
    lever = tuple(float(a) for a in obs_raw.get("lever_arm_m", (0.0, 0.0, 0.0)))
    if len(lever) != 3 or max(abs(a) for a in lever) > 500.0:
        raise ValueError(f"observation.lever_arm_m: 3 lengths (m, body axes, each within "
                         f"±500 m), got {lever!r}")
    initial = _section(cfg, "initial", InitialErrors)
    sim = dict(cfg.get("sim") or {})
    allowed_sim = {"dt_s", "substeps", "chunk_s", "vertical_damping_period_s", "imu_rate_hz"}
    for key in sim:
        if key not in allowed_sim:
            raise ValueError(f"sim.{key}: unknown key; allowed: {', '.join(sorted(allowed_sim))}")
    dt_s = float(sim.get("dt_s", 1.0))
    _positive(dt_s, "sim.dt_s")
    if abs(duration_s / dt_s - round(duration_s / dt_s)) > 1e-6:
        raise ValueError(f"duration_h: {duration_h} h is not a whole number of sim.dt_s steps")
    substeps = sim.get("substeps", 4)
    _positive(substeps, "sim.substeps", integer=True)
    chunk_s = float(sim.get("chunk_s", 300.0))
    _positive(chunk_s, "sim.chunk_s")
    vdp = float(sim.get("vertical_damping_period_s", 100.0))
    _positive(vdp, "sim.vertical_damping_period_s")
    if offset < 0:
        raise ValueError(f"rotation.offset_s: must be >= 0, got {offset}")
    imu_rate_hz = float(sim.get("imu_rate_hz", 100.0))
    _positive(imu_rate_hz, "sim.imu_rate_hz")
    per_step = imu_rate_hz * dt_s
    if fidelity == "strapdown" and (abs(per_step - round(per_step)) > 1e-9 or round(per_step) % 2):
        raise ValueError(f"sim.imu_rate_hz: {imu_rate_hz:g}; allowed: an even number of IMU "
                         f"samples per sim.dt_s ({dt_s:g} s), e.g. 100, 200, 50")

    scenario = Scenario(duration_s=duration_s, dt_s=dt_s, substeps=int(substeps), chunk_s=chunk_s,
                        vertical_damping_period_s=vdp, motion=motion, rotation=scheme,
                        offsets_s=(0.0, offset), mounting_deg=mounting, lever_arm_m=lever,
                        imu=imu, faults=faults,
                        observation=obs, initial=initial, seed=int(seed), fidelity=fidelity,
                        imu_rate_hz=imu_rate_hz)
    filt = _section(cfg, "filter", FilterSettings, drop=("name",))
    filt.validate()
    diag = _section(cfg, "diagnosis", DiagnosisSettings, drop=("name",))
    diag.validate(dt_s)
    store = _section(cfg, "store", StoreSettings)
    if store.every_s < dt_s or abs(store.every_s / dt_s - round(store.every_s / dt_s)) > 1e-9:
        raise ValueError(f"store.every_s: {store.every_s}; allowed: a whole multiple of "
                         f"sim.dt_s ({dt_s:g} s)")
    if store.compression not in ("gzip", "lzf", "none"):
        raise ValueError(f"store.compression: {store.compression!r}; allowed: gzip, lzf, none")
    progress = cfg.get("progress", "auto")
    if progress not in ("auto", "on", "off", True, False):
        raise ValueError(f"progress: {progress!r}; allowed: auto, on, off")
    return RunConfig(scenario=scenario, filter=filt, diagnosis=diag, store=store,
                     n_trajectories=int(cfg.get("n_trajectories", 24)), shard=int(shard),
                     batch_size=int(cfg.get("batch_size", 512)), device=device, backend=backend,
                     dtype=dtype,
                     fidelity=fidelity, output_dir=str(cfg.get("output_dir", "datasets/default")),
                     threads=int(cfg.get("threads", 0)), progress=str(progress), task=task,
                     resolved=cfg)
