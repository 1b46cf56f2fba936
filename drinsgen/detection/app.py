"""``drinsgen-detect``: run a detector over a stored dataset and write its predictions.

    drinsgen-detect dataset=datasets/default detector=cusum            # a built-in detector
    drinsgen-detect fit=true dataset=TRAIN detector=learned model=m.joblib   # fit, save
    drinsgen-detect dataset=TEST detector=learned model=m.joblib       # apply the fitted one
    drinsgen-detect fit=true dataset=TRAIN val=VAL detector=sequence model=m.pt   # the TCN on z
    drinsgen-detect fit=true dataset=TRAIN detector=window model=w.json           # ruptures on z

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
from .sequence import SequenceSettings
from .window import WindowSettings
from .settings import DETECTORS, Chi2Settings, CusumSettings

#: the learned detector's keys that may change when a fitted model is applied
DECISION_KEYS = ("threshold", "confirm_s")


#: the detectors applied from a model file, fitted first with ``fit=true``
FITTED = ("learned", "sequence", "window")
#: the model file each writes (its format)
MODEL_FILE = {"learned": "FILE.joblib", "sequence": "FILE.pt", "window": "FILE.json"}


def _settings(cls, values: dict, key: str):
    try:
        return cls(**values)
    except TypeError:
        allowed = ", ".join(f.name for f in dataclasses.fields(cls))
        raise ValueError(f"{key}: unknown key in {sorted(values)}; allowed: {allowed}") from None


def _check(detector: str, fit: bool, model, val, given: dict) -> None:
    """The combinations of detector, fit, model, val and settings, refused before any work."""
    if detector not in DETECTORS:
        raise ValueError(f"detector: {detector!r}; allowed: {', '.join(DETECTORS)}")
    if fit and detector not in FITTED:
        raise ValueError(f"fit: true fits a detector from a training dataset; allowed with "
                         f"detector={'|'.join(FITTED)}, not {detector}")
    if detector in FITTED and not model:
        raise ValueError(f"model: missing; allowed: model={MODEL_FILE[detector]}, the {detector} "
                         f"detector's file (written by fit=true)")
    if detector not in FITTED and model:
        raise ValueError(f"model: only for detector={'|'.join(FITTED)}, not {detector}")
    for name, values in given.items():
        if values and name != detector:
            raise ValueError(f"{name}.*: only for detector={name}, not {detector}")
    if val and not (fit and detector == "sequence"):
        raise ValueError("val: the validation dataset of fit=true detector=sequence; allowed only there")
    if fit and detector == "sequence" and not val:
        raise ValueError("val: missing; allowed: val=PATH, the validation dataset the sequence "
                         "detector's threshold is set on")
    if not fit and detector in FITTED:
        allowed = DECISION_KEYS if detector == "learned" else ()
        fixed = sorted(set(given[detector]) - set(allowed))
        if fixed:
            open_ = ", ".join(f"{detector}.{k}" for k in allowed) or "none"
            raise ValueError(f"{detector}.{fixed[0]}: fixed when the model was fitted; allowed when "
                             f"applying one: {open_}")


def _fit(ds, detector: str, model: str, val, values: dict, batch: int) -> str:
    """Fit ``detector`` on ``ds`` (and ``val``), save it to ``model``, say what was fitted."""
    if detector == "learned":
        from .learned import fit_learned
        settings = _settings(LearnedSettings, values, "learned")
        fitted = fit_learned(ds, settings, batch)
        fitted.save(model)
        tr = fitted.metadata["training"]
        print(f"learned: {settings.classifier} fitted on {tr['n_rows']} samples of {tr['n_runs']} "
              f"runs of {ds.name} ({tr['config_hash']}); model: {model}")
    elif detector == "sequence":
        from .sequence import SequenceSettings, fit_sequence, save_sequence
        net, meta = fit_sequence(ds, open_dataset(val), _settings(SequenceSettings, values, "sequence"),
                                 batch)
        save_sequence(model, net, meta)
        tr, dec = meta["training"], meta["decision"]
        print(f"sequence: a causal TCN of {meta['parameters']} parameters trained on "
              f"{tr['n_bins']} bins of {tr['n_runs']} runs of {ds.name} ({tr['config_hash']}) in "
              f"{tr['training_s']:.1f} s on {tr['device']}; threshold at {dec['false_alarm_per_h']:g} "
              f"false alarms per hour on {dec['name']} ({dec['hours']:.0f} h); model: {model} "
              f"({meta['file_bytes']} bytes)")
    else:
        from .window import WindowSettings, fit_window, save_window
        fitted = fit_window(ds, _settings(WindowSettings, values, "window"), batch)
        save_window(model, fitted)
        dec = fitted.metadata["decision"]
        print(f"window: scale and threshold set on {fitted.metadata['training']['fault_free_runs']} "
              f"fault-free runs of {ds.name} ({dec['hours']:.0f} h, {dec['false_alarm_per_h']:g} "
              f"false alarms per hour); model: {model}")
    return model


def _load(detector: str, model: str, ds, values: dict):
    """The fitted ``detector`` from ``model``, refused for a dataset stored otherwise."""
    if detector == "learned":
        from .learned import load_learned
        det = load_learned(model, ds, values.get("threshold"), values.get("confirm_s"))
        return det, det.metadata["training"]["config_hash"]
    if detector == "sequence":
        from .sequence import load_sequence
        det = load_sequence(model, ds)
    else:
        from .window import load_window
        det = load_window(model, ds)
    return det, det.metadata["training"]["config_hash"]


def detect(dataset: str, detector: str, output: str | None = None, fit: bool = False,
           model: str | None = None, batch: int = 256, samples: int | None = None,
           detection: dict | None = None, diagnosis: dict | None = None,
           learned: dict | None = None, val: str | None = None, sequence: dict | None = None,
           window: dict | None = None) -> str:
    """Fit a detector from a model, or run a detector over ``dataset`` and write its predictions.

    Parameters
    ----------
    dataset : str
        A shard file or a dataset folder (one configuration); the training dataset with
        ``fit``.
    detector : str
        One of :data:`~drinsgen.detection.settings.DETECTORS`.
    output : str, optional
        The predictions file (default ``predictions/<dataset name>-<config hash>-<detector>.h5``).
    fit : bool
        Fit ``learned``, ``sequence`` or ``window`` on ``dataset`` and save it to ``model``.
    model : str, optional
        The fitted detector's file (required for those three): joblib (learned), torch
        (sequence) or JSON (window).
    batch, samples : int
        Trajectories and stored samples read at once (memory only).
    detection, diagnosis : dict, optional
        Non-None values over the dataset's own ``detection`` / ``diagnosis`` settings.
    learned, sequence, window : dict, optional
        Non-None settings of those detectors when fitting
        (:class:`~drinsgen.detection.learned.LearnedSettings`,
        :class:`~drinsgen.detection.sequence.SequenceSettings`,
        :class:`~drinsgen.detection.window.WindowSettings`); when applying, only
        ``learned.threshold`` and ``learned.confirm_s``.
    val : str, optional
        The validation dataset of ``fit=true detector=sequence`` (its threshold).

    Returns
    -------
    str: the file written (the model when fitting, else the predictions).
    """
    given = {name: {k: v for k, v in (values or {}).items() if v is not None}
             for name, values in (("learned", learned), ("sequence", sequence), ("window", window))}
    _check(detector, fit, model, val, given)
    if not isinstance(batch, int) or batch < 1:
        raise ValueError(f"batch: {batch!r}; allowed: an integer >= 1")
    if samples is not None and samples < 1:
        raise ValueError(f"samples: {samples!r}; allowed: an integer >= 1, or null")
    ds = open_dataset(dataset)
    if fit:
        return _fit(ds, detector, model, val, given[detector], batch)
    from .offline import dataset_settings, make_offline_detector, run_offline, write_predictions
    sigma0 = None
    if detector in FITTED:
        det, trained_on = _load(detector, model, ds, given[detector])
        extra = {"model": os.path.abspath(model), "model_training_config_hash": trained_on}
    else:
        settings = dataset_settings(ds, detection, diagnosis)
        det = make_offline_detector(detector, ds, *settings)
        extra, sigma0 = {}, settings[1].sigma0
    output = output or os.path.join(
        "predictions", f"{ds.name}-{ds.attrs['config_hash']}-{detector}.h5")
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
def _optional(cls, name: str, skip=(), untyped=()):
    """A structured-config node with the fields of ``cls``, each Optional and None by
    default: None leaves the value to the dataset (or the model). The fields ``untyped``
    take any value (``cls`` converts and checks them)."""
    hints = typing.get_type_hints(cls)
    spec = []
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        t = hints[f.name]
        t = Any if t is object or f.name in untyped else Optional[t]
        spec.append((f.name, t, field(default=None)))
    return dataclasses.make_dataclass(name, spec)


Chi2Overrides = _optional(Chi2Settings, "Chi2Overrides")
CusumOverrides = _optional(CusumSettings, "CusumOverrides")
# diagnosis.threshold: one value or 12, converted by DiagnosisSettings
DiagnosisOverrides = _optional(DiagnosisSettings, "DiagnosisOverrides", untyped=("threshold",))


@dataclass
class DetectionOverrides:
    chi2: Chi2Overrides = field(default_factory=Chi2Overrides)
    cusum: CusumOverrides = field(default_factory=CusumOverrides)


LearnedOverrides = _optional(LearnedSettings, "LearnedOverrides")
SequenceOverrides = _optional(SequenceSettings, "SequenceOverrides")
WindowOverrides = _optional(WindowSettings, "WindowOverrides")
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
    val: Optional[str] = None
    sequence: SequenceOverrides = field(default_factory=SequenceOverrides)
    window: WindowOverrides = field(default_factory=WindowOverrides)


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
           plain["detection"], plain["diagnosis"], plain["learned"], cfg.val, plain["sequence"],
           plain["window"])


def main():
    """The ``drinsgen-detect`` command: a bad value or path stops with one line on stderr."""
    run_hydra("drinsgen-detect", _hydra_main, schema=DetectConfig)


__all__ = ["DECISION_KEYS", "detect", "Chi2Overrides", "CusumOverrides", "DiagnosisOverrides",
           "DetectionOverrides", "LearnedOverrides", "DetectorChoice", "DetectConfig", "main"]


if __name__ == "__main__":  # pragma: no cover
    main()
