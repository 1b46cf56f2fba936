"""The configuration schema: Hydra structured configs, registered in Hydra's ConfigStore.

``conf/config.yaml`` starts its defaults list with ``config_schema`` (Hydra's "extending
configs" pattern), so every preset and every command-line override is checked against
:class:`Config` while Hydra composes, before any work starts: an unknown key, a value of
the wrong type or a name outside a choice fails with OmegaConf's message, which names the
full key and, for a choice, the allowed values. What types cannot say (ranges, a whole
number of steps, an onset inside the run) stays in :func:`drinsgen.config.build_run_config`
and the settings' ``validate()``.

Declared once: a section's field names, types and defaults are those of its domain
dataclass (:class:`~drinsgen.model.imu.ImuGrade`,
:class:`~drinsgen.estimation.filter.FilterSettings`, …); the nodes below are derived from
them, with a choice (an :class:`enum.Enum`) where a field takes one of a few names, and take
the dataclass's default for every field a preset leaves out. So the composed configuration
is complete and canonical (``--cfg job`` shows every value a run uses): the same run
gives the same resolved configuration, stored in each shard and hashed by
``RunConfig.data_hash()``, however its presets and overrides spell it, and a preset holds
only what differs from the defaults (``tests/test_architecture.py`` checks). The keys of
no domain dataclass (the run's size, seed, device, …; the benchmark's name, split and
size) have their values in ``conf/config.yaml`` and the benchmark presets.
"""

from __future__ import annotations

import dataclasses
import enum
import typing
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Tuple

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from .backend import BACKENDS
from .detection.settings import IN_PASS, Chi2Settings, CusumSettings, GlrSettings
from .estimation.diagnosis import DiagnosisSettings
from .estimation.filter import FORMS, VARIANTS, FilterSettings
from .io.storage import StoreSettings
from .model.faults import KINDS, MODES, FaultScenario
from .model.imu import ImuGrade
from .model.observation import ObservationNoise
from .model.realism import SOURCES, ErrorSources
from .model.rotation import RotationSettings
from .model.scenario import InitialErrors, Scenario, SimSettings
from .model.trajectory import ShipMotion


def _choice(name: str, values) -> type[enum.Enum]:
    """An Enum whose members are named (and valued) by ``values``: what OmegaConf checks a
    name against and lists when it is not one of them."""
    return enum.Enum(name, [(v, v) for v in values], module=__name__, qualname=name)


Task = _choice("Task", ("generate", "observability"))
Fidelity = _choice("Fidelity", ("error_state", "strapdown"))
Dtype = _choice("Dtype", ("float64", "float32"))
Backend = _choice("Backend", BACKENDS)
Progress = _choice("Progress", ("auto", "on", "off"))
FilterVariant = _choice("FilterVariant", VARIANTS)
FilterForm = _choice("FilterForm", FORMS)
FaultMode = _choice("FaultMode", MODES)
FaultKind = _choice("FaultKind", KINDS)
FaultSign = _choice("FaultSign", ("positive", "random"))
FaultAssignment = _choice("FaultAssignment", ("balanced", "random"))
Compression = _choice("Compression", ("gzip", "none"))
TrajectoryKind = _choice("TrajectoryKind", ("moored", "cruise"))
Axis = _choice("Axis", ("x", "y", "z"))
Reduce = _choice("Reduce", ("sample", "mean"))
DetectorName = _choice("DetectorName", IN_PASS)
RealismSource = _choice("RealismSource", SOURCES)
#: the benchmark's tiers, splits and sizes (checked in drinsgen.config: plain strings here,
#: so that ``dataset_name: ${benchmark.name}-…`` interpolates their names)
BENCHMARK_CHOICES = {"name": ("paper", "sweep", "realistic"), "split": ("train", "val", "test"),
                     "size": ("mini", "full", "large")}


# ------------------------------------------------------------------------------ nodes
def _default(f: dataclasses.Field):
    """The structured-config default of dataclass field ``f``: its own default or default
    factory, ``???`` where it has none."""
    if f.default is not dataclasses.MISSING:
        return field(default=f.default)
    if f.default_factory is not dataclasses.MISSING:
        return field(default_factory=f.default_factory)
    return field(default=MISSING)


def _node(cls, name: str, extra: dict | None = None, **types):
    """A structured-config node with the fields of dataclass ``cls`` (then ``extra``: name →
    (type, the dataclass field that owns its default)), typed as there unless ``types``
    says otherwise (``object`` becomes ``Any``), each with the dataclass's default."""
    hints = typing.get_type_hints(cls)
    spec = [(f.name, types.get(f.name, hints[f.name]), _default(f)) for f in dataclasses.fields(cls)]
    spec += [(n, t, _default(owner)) for n, (t, owner) in (extra or {}).items()]
    node = dataclasses.make_dataclass(name, [(n, Any if t is object else t, d) for n, t, d in spec])
    node.__module__, node.__qualname__ = __name__, name  # importable: configs pickle
    node.__doc__ = f"Schema of {cls.__module__}.{cls.__qualname__} (see drinsgen.schema)."
    return node


def _field(cls, name: str) -> dataclasses.Field:
    return next(f for f in dataclasses.fields(cls) if f.name == name)


@dataclass
class FaultCaseSchema:
    sensor: str = MISSING
    magnitude: float = MISSING
    onset_s: float = MISSING


ImuSchema = _node(ImuGrade, "ImuSchema")
RotationSchema = _node(RotationSettings, "RotationSchema", sequence=List[Any],
                       outer_axis=Axis, inner_axis=Axis)
TrajectorySchema = _node(ShipMotion, "TrajectorySchema", kind=TrajectoryKind)
FaultsSchema = _node(FaultScenario, "FaultsSchema", mode=FaultMode, kind=FaultKind,
                     cases=List[FaultCaseSchema], sign=FaultSign, assignment=FaultAssignment,
                     kinds=List[FaultKind])
RealismSchema = _node(ErrorSources, "RealismSchema", sources=List[RealismSource])
FilterSchema = _node(FilterSettings, "FilterSchema", variant=FilterVariant, form=FilterForm)
# one value or 12 (sensor order): DiagnosisSettings converts and checks it (naming the field)
DiagnosisSchema = _node(DiagnosisSettings, "DiagnosisSchema", threshold=Any)
ObservationSchema = _node(ObservationNoise, "ObservationSchema",
                          extra={"mounting_deg": (Tuple[float, float, float],
                                                  _field(Scenario, "mounting_deg")),
                                 "lever_arm_m": (Tuple[float, float, float],
                                                 _field(Scenario, "lever_arm_m"))})
StoreSchema = _node(StoreSettings, "StoreSchema", compression=Compression, reduce=Reduce,
                    z_reduce=Optional[Reduce])
Chi2Schema = _node(Chi2Settings, "Chi2Schema", variant=FilterVariant)
CusumSchema = _node(CusumSettings, "CusumSchema", variant=FilterVariant)
GlrSchema = _node(GlrSettings, "GlrSchema")


@dataclass
class DetectionSchema:
    """Schema of drinsgen.detection.settings.DetectionSettings (see drinsgen.schema)."""

    chi2: Chi2Schema = field(default_factory=Chi2Schema)
    cusum: CusumSchema = field(default_factory=CusumSchema)
    glr: GlrSchema = field(default_factory=GlrSchema)
InitialSchema = _node(InitialErrors, "InitialSchema")
SimSchema = _node(SimSettings, "SimSchema")


@dataclass
class BenchmarkSchema:
    """A named benchmark tier and its split and size (``conf/benchmark``, ``conf/split``,
    ``conf/size``): what its manifest is named by (``drinsgen-verify``). No domain
    dataclass owns these: a run that names no split has no benchmark section."""

    name: str = MISSING
    version: int = MISSING
    #: the seed of each split (train, val, test)
    seeds: Dict[str, int] = MISSING
    split: str = MISSING
    size: str = MISSING
    #: the shards a split of this size is cut into (``shard=range(0, shards)``)
    shards: int = 1


@dataclass
class Config:
    """The generator's primary config (``conf/config.yaml`` gives the values)."""

    imu: ImuSchema = field(default_factory=ImuSchema)
    rotation: RotationSchema = field(default_factory=RotationSchema)
    trajectory: TrajectorySchema = field(default_factory=TrajectorySchema)
    faults: FaultsSchema = field(default_factory=FaultsSchema)
    realism: RealismSchema = field(default_factory=RealismSchema)
    filter: FilterSchema = field(default_factory=FilterSchema)
    diagnosis: DiagnosisSchema = field(default_factory=DiagnosisSchema)
    observation: ObservationSchema = field(default_factory=ObservationSchema)
    store: StoreSchema = field(default_factory=StoreSchema)
    initial: InitialSchema = field(default_factory=InitialSchema)
    sim: SimSchema = field(default_factory=SimSchema)
    detection: DetectionSchema = field(default_factory=DetectionSchema)
    benchmark: BenchmarkSchema = field(default_factory=BenchmarkSchema)
    #: detectors run in the same pass beside the configured filter's Bayes test
    detectors: List[DetectorName] = field(default_factory=list)
    task: Task = MISSING
    dataset_name: str = MISSING
    n_trajectories: int = MISSING
    duration_h: float = MISSING
    seed: int = MISSING
    shard: int = MISSING
    batch_size: int = MISSING
    device: str = MISSING
    backend: Backend = MISSING
    dtype: Dtype = MISSING
    fidelity: Fidelity = MISSING
    threads: int = MISSING
    progress: Progress = MISSING
    output_dir: str = MISSING


def register() -> None:
    """Put the schemas in Hydra's ConfigStore (done on import; idempotent)."""
    cs = ConfigStore.instance()
    cs.store(name="config_schema", node=Config)


register()


__all__ = ["Task", "Fidelity", "Dtype", "Backend", "Progress", "FilterVariant", "FilterForm",
           "FaultMode", "FaultKind", "FaultSign", "FaultAssignment", "Compression",
           "TrajectoryKind", "Axis", "Reduce", "DetectorName", "RealismSource",
           "BENCHMARK_CHOICES", "StoreSettings", "SimSettings", "RotationSettings",
           "FaultCaseSchema", "ImuSchema", "RotationSchema", "TrajectorySchema", "FaultsSchema",
           "RealismSchema", "FilterSchema", "DiagnosisSchema", "ObservationSchema", "StoreSchema",
           "Chi2Schema", "CusumSchema", "DetectionSchema", "InitialSchema", "SimSchema",
           "BenchmarkSchema", "Config", "register"]
