"""``drinsgen-detect``: run a detector over a stored dataset and write its predictions.

    drinsgen-detect dataset=datasets/default detector=cusum            # a built-in detector
    drinsgen-detect fit=true dataset=TRAIN detector=learned model=m.joblib   # fit, save
    drinsgen-detect dataset=TEST detector=learned model=m.joblib       # apply the fitted one

The predictions file (default ``predictions/<dataset>-<config hash>-<detector>.h5``) holds the detector's
record over every run (:func:`~drinsgen.detection.offline.write_predictions`); the built-in
detectors take the settings the dataset was generated with, ``detection.*`` and
``diagnosis.*`` put other values over them.
"""

from __future__ import annotations

import dataclasses
import enum
import os
import typing
from dataclasses import dataclass, field, replace
from typing import Any, Optional

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

from ..cli import check_keys, run_hydra, user_errors
from ..conf import CONFIG_DIR
from ..estimation.diagnosis import DiagnosisSettings
from ..io.data import open_dataset
from .learned import LearnedSettings
from .settings import DETECTORS, Chi2Settings, CusumSettings

#: the learned detector's keys that may change when a fitted model is applied
DECISION_KEYS = ("threshold", "confirm_s")


def detect(dataset: str, detector: str, output: str | None = None, fit: bool = False,
           model: str | None = None, batch: int = 256, samples: int | None = None,
           detection: dict | None = None, diagnosis: dict | None = None,
           learned: dict | None = None) -> str:
    """Fit the learned detector, or run a detector over ``dataset`` and write its predictions.

    Parameters
    ----------
    dataset : str
        A shard file or a dataset folder (one configuration).
    detector : str
        One of :data:`~drinsgen.detection.settings.DETECTORS`.
    output : str, optional
        The predictions file (default ``predictions/<dataset name>-<config hash>-<detector>.h5``).
    fit : bool
        Fit the learned detector on ``dataset`` and save it to ``model`` instead.
    model : str, optional
        The learned detector's joblib file (required with ``detector=learned``).
    batch, samples : int
        Trajectories and stored samples read at once (memory only).
    detection, diagnosis : dict, optional
        Non-None values over the dataset's own ``detection`` / ``diagnosis`` settings.
    learned : dict, optional
        Non-None :class:`~drinsgen.detection.learned.LearnedSettings` values; when applying,
        only ``threshold`` and ``confirm_s``.

    Returns
    -------
    str: the file written (the model when fitting, else the predictions).
    """
    learned = {k: v for k, v in (learned or {}).items() if v is not None}
    if detector not in DETECTORS:
        raise ValueError(f"detector: {detector!r}; allowed: {', '.join(DETECTORS)}")
    if fit and detector != "learned":
        raise ValueError(f"fit: true fits the learned detector; allowed with detector=learned, "
                         f"not {detector}")
    if detector == "learned" and not model:
        raise ValueError("model: missing; allowed: model=FILE.joblib, the learned detector's file "
                         "(written by fit=true)")
    if detector != "learned" and (model or learned):
        raise ValueError(f"model / learned.*: only for detector=learned, not {detector}")
    if not fit and detector == "learned":
        fixed = sorted(set(learned) - set(DECISION_KEYS))
        if fixed:
            raise ValueError(f"learned.{fixed[0]}: fixed when the model was fitted; allowed when "
                             f"applying one: {', '.join(f'learned.{k}' for k in DECISION_KEYS)}")
    if not isinstance(batch, int) or batch < 1:
        raise ValueError(f"batch: {batch!r}; allowed: an integer >= 1")
    if samples is not None and samples < 1:
        raise ValueError(f"samples: {samples!r}; allowed: an integer >= 1, or null")
    ds = open_dataset(dataset)
    if fit:
        from .learned import fit_learned
        try:
            settings = LearnedSettings(**learned)
        except TypeError:
            allowed = ", ".join(f.name for f in dataclasses.fields(LearnedSettings))
            raise ValueError(f"learned: unknown key in {sorted(learned)}; allowed: {allowed}") from None
        fitted = fit_learned(ds, settings, batch)
        fitted.save(model)
        tr = fitted.metadata["training"]
        print(f"learned: {settings.classifier} fitted on {tr['n_rows']} samples of {tr['n_runs']} "
              f"runs of {ds.name} ({tr['config_hash']}); model: {model}")
        return model
    from .offline import dataset_settings, make_offline_detector, run_offline, write_predictions
    if detector == "learned":
        from .learned import load_learned
        det = load_learned(model, ds, learned.get("threshold"), learned.get("confirm_s"))
        extra = {"model": os.path.abspath(model),
                 "model_training_config_hash": det.metadata["training"]["config_hash"]}
    else:
        settings = dataset_settings(ds, detection, diagnosis)
        det = make_offline_detector(detector, ds, *settings)
        extra = {}
    output = output or os.path.join(
        "predictions", f"{ds.name}-{ds.attrs['config_hash']}-{detector}.h5")
    sigma0 = None if detector == "learned" else settings[1].sigma0
    record = run_offline(det, ds, sigma0=sigma0, batch=batch, samples=samples)
    if record.name in ds.detector_names:  # the pass's own record keeps the name
        record = replace(record, name=f"{record.name}_offline")
    write_predictions(output, ds, record, extra)
    v = record.verdicts
    faulty = ds.labels["fault_sensor"] >= 0
    print(f"{detector} over {ds.name}: {int(v.alarm.sum())} of {ds.n_runs} runs alarmed, "
          f"{int((v.n_alarms_pre_onset > 0).sum())} before the onset; {int(v.post_onset_alarm[faulty].sum())} "
          f"of {int(faulty.sum())} faults detected")
    print(f"predictions: {output}")
    return output


# ------------------------------------------------------------------------------- the schema
def _optional(cls, name: str, skip=()):
    """A structured-config node with the fields of ``cls``, each Optional and None by
    default: None leaves the value to the dataset (or the model)."""
    hints = typing.get_type_hints(cls)
    spec = []
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        t = hints[f.name]
        t = Any if t is object else Optional[t]
        spec.append((f.name, t, field(default=None)))
    return dataclasses.make_dataclass(name, spec)


Chi2Overrides = _optional(Chi2Settings, "Chi2Overrides")
CusumOverrides = _optional(CusumSettings, "CusumOverrides")
DiagnosisOverrides = _optional(DiagnosisSettings, "DiagnosisOverrides")


@dataclass
class DetectionOverrides:
    chi2: Chi2Overrides = field(default_factory=Chi2Overrides)
    cusum: CusumOverrides = field(default_factory=CusumOverrides)


LearnedOverrides = _optional(LearnedSettings, "LearnedOverrides")
DetectorChoice = enum.Enum("DetectorChoice", [(v, v) for v in DETECTORS], module=__name__)


@dataclass
class DetectConfig:
    """Schema of ``conf/detect.yaml`` (registered as ``detect_schema``): types and choices
    checked when Hydra composes."""

    dataset: str = MISSING
    detector: DetectorChoice = MISSING
    output: Optional[str] = None
    fit: bool = False
    model: Optional[str] = None
    batch: int = 256
    samples: Optional[int] = None
    detection: DetectionOverrides = field(default_factory=DetectionOverrides)
    diagnosis: DiagnosisOverrides = field(default_factory=DiagnosisOverrides)
    learned: LearnedOverrides = field(default_factory=LearnedOverrides)


ConfigStore.instance().store(name="detect_schema", node=DetectConfig)


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="detect")
@user_errors("drinsgen-detect", on_interrupt=lambda cfg: "no new predictions file or model was written "
             "(each is written whole, at the end)")
def _hydra_main(cfg: DictConfig):
    check_keys(cfg, DetectConfig)
    for key, what in (("dataset", "dataset=PATH, a shard file or a dataset folder"),
                      ("detector", f"detector=NAME, one of {', '.join(DETECTORS)}")):
        if OmegaConf.is_missing(cfg, key):
            raise ValueError(f"{key}: missing; allowed: {what}")
    plain = OmegaConf.to_container(cfg, resolve=True)
    detect(cfg.dataset, cfg.detector.name, cfg.output, cfg.fit, cfg.model, cfg.batch, cfg.samples,
           plain["detection"], plain["diagnosis"], plain["learned"])


def main():
    """The ``drinsgen-detect`` command: a bad value or path stops with one line on stderr."""
    run_hydra("drinsgen-detect", _hydra_main, schema=DetectConfig)


__all__ = ["DECISION_KEYS", "detect", "Chi2Overrides", "CusumOverrides", "DiagnosisOverrides",
           "DetectionOverrides", "LearnedOverrides", "DetectorChoice", "DetectConfig", "main"]


if __name__ == "__main__":  # pragma: no cover
    main()
