"""``drinseval dataset=PATH``: metrics.json, report.md and figures/*.png for a dataset.

PATH may hold several configurations (the jobs of a sweep): each is scored and one
comparison table and ROC plot across them is added, labelled by how their configs differ.

Every dataset also gets a leaderboard of its detectors: each ``/detectors/<name>`` group
(the primary from ``/verdicts`` if there is none) and each predictions file given with
``predictions=FILE`` or ``predictions=[A,B]`` (matched to its dataset by config hash).
"""

from __future__ import annotations

import enum
import json
import os
from dataclasses import dataclass

from typing import Any

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf

from drinsgen.cli import check_keys, run_hydra, user_errors
from drinsgen.conf import CONFIG_DIR

from drinsgen.io.data import open_datasets

from .leaderboard import leaderboard
from .metrics import dataset_runs, primary_name, primary_record, run_table, score
from .pairwise import compare
from .protocol import DEFAULT_FALSE_ALARMS_PER_HOUR, DEFAULT_HORIZON_S, false_share_target, matched_windows
from .predictions import Predictions, PredictionsError, load_predictions, read_raw
from .report import headline, leaderboard_line, write_report


def _flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _labels(datasets) -> list[str]:
    """Label each dataset by the config keys in which the datasets differ."""
    flat = [_flatten(ds.config) for ds in datasets]
    keys = sorted({k for f in flat for k in f if k not in ("output_dir", "shard", "dataset_name")})
    differ = [k for k in keys if len({json.dumps(f.get(k), default=str) for f in flat}) > 1]
    return [", ".join(f"{k}={f.get(k)}" for k in differ) or ds.name for f, ds in zip(flat, datasets)]


def _prediction_paths(predictions) -> list[str]:
    if predictions is None or predictions == "":
        return []
    if isinstance(predictions, (str, os.PathLike)):
        return [os.fspath(predictions)]
    if isinstance(predictions, (list, tuple, ListConfig)):
        return [os.fspath(p) for p in predictions]
    raise ValueError(f"predictions: {predictions!r}; allowed: a file (.h5, .hdf5, .npz, .csv) or a list [A,B]")


def _assign(datasets, paths: list[str], where: str) -> list[list[str]]:
    """The predictions files of each dataset: by config hash when there are several."""
    if len(datasets) == 1:
        return [paths]  # a foreign hash is refused with the file's own message
    hashes = [str(ds.attrs["config_hash"]) for ds in datasets]
    out = [[] for _ in datasets]
    for p in paths:
        h = str(read_raw(p).get("config_hash", ""))
        if h not in hashes:
            raise PredictionsError(f"{p}: config_hash {h!r} is of none of the {len(datasets)} datasets "
                                   f"under {where}")
        out[hashes.index(h)].append(p)
    return out


def score_detectors(ds, prediction_paths=(), fa_target_per_hour=DEFAULT_FALSE_ALARMS_PER_HOUR,
                    horizon_s: float = DEFAULT_HORIZON_S, paired: dict | None = None) -> dict[str, dict]:
    """Full metrics of every detector of a dataset, by name: each ``/detectors/<name>`` (the
    primary from ``/verdicts`` when the dataset has none) and each predictions file, all on
    the same time-matched windows.

    Parameters
    ----------
    ds : Dataset
        The dataset.
    prediction_paths : sequence of str or Predictions
        Predictions files made for it (or already loaded with :func:`load_predictions`).
    fa_target_per_hour : float
        r*, the false-alarm rate at which detection probabilities are read.
    horizon_s : float
        H (s), the detection horizon and the windows' length.
    paired : dict, optional
        Filled with each detector's per-run outcomes and the windows (``"_windows"``), for
        :func:`~drinsgen.evaluate.pairwise.compare`.

    Returns
    -------
    dict: detector name → metrics.  Raises ``PredictionsError`` for two detectors of one name.
    """
    out, source = {}, {}
    paired = {} if paired is None else paired
    windows = matched_windows(dataset_runs(ds), horizon_s)
    paired["_windows"] = windows
    records = [(name, ds.detector(name), 1.0, "/detectors") for name in ds.detector_names] or \
        [(primary_name(ds), primary_record(ds), None, "/verdicts")]
    for p in prediction_paths:
        pred = p if isinstance(p, Predictions) else load_predictions(p, ds)
        records.append((pred.record.name, pred.record, pred.threshold, pred.path))
    for name, record, h_ref, where in records:
        if name in out:
            raise PredictionsError(f"{where}: detector: {name!r} is already taken by {source[name]}; "
                                   "set another 'detector' name in the file")
        out[name], paired[name] = score(ds, record, h_ref, fa_target_per_hour, horizon_s, windows)
        if where not in ("/detectors", "/verdicts"):
            out[name]["predictions_file"] = where
        source[name] = where
    return out


def score_dataset(ds, predictions=(), fa_target_per_hour: float = DEFAULT_FALSE_ALARMS_PER_HOUR,
                  horizon_s: float = DEFAULT_HORIZON_S) -> dict:
    """Every detector of one dataset scored, compared pair by pair and ranked.

    Parameters
    ----------
    ds : Dataset
        The dataset.
    predictions : sequence of str or Predictions
        Predictions files of external detectors.
    fa_target_per_hour : float
        r*, the false-alarm rate (per hour) of the ranking quantity.
    horizon_s : float
        H (s).

    Returns
    -------
    dict: the primary detector's metrics, with ``detectors`` (name → metrics),
    ``comparisons`` (:func:`~.pairwise.compare`) and ``leaderboard``.
    """
    paired = {}
    detectors = score_detectors(ds, list(predictions), fa_target_per_hour, horizon_s, paired)
    primary = primary_name(ds)
    m = dict(detectors[primary]) if primary in detectors else \
        score(ds, None, None, fa_target_per_hour, horizon_s, paired["_windows"])[0]
    m["detectors"] = detectors
    m["comparisons"] = compare(paired, false_share_target(fa_target_per_hour, horizon_s))
    m["leaderboard"] = leaderboard(detectors, m["comparisons"])
    return m


def evaluate(dataset: str, output_dir: str, figures: bool = True, traces: str = "summary",
             predictions=None, fa_target_per_hour: float = DEFAULT_FALSE_ALARMS_PER_HOUR,
             horizon_h: float = DEFAULT_HORIZON_S / 3600.0) -> dict:
    """Score every dataset under ``dataset`` and write metrics.json, report.md and figures.

    Parameters
    ----------
    dataset : str
        A shard file, a dataset folder or a multirun folder.
    output_dir : str
        Where the results go (one subfolder per configuration when there are several).
    figures : bool
        Write the PNG figures.
    traces : str
        ``summary`` or ``per_run`` diagnosis-function traces.
    predictions : str or list of str, optional
        Predictions files of external detectors (see :mod:`.predictions`).
    fa_target_per_hour : float
        r*, the false-alarm rate (per hour) at which the leaderboard reads detection.
    horizon_h : float
        H (h): detections within it after the onset, and the time-matched windows' length.

    Returns
    -------
    dict: the metrics of the one dataset (the primary detector's keys, plus ``detectors``
    and ``leaderboard``), or ``{"datasets": [...]}``.
    """
    if traces not in ("summary", "per_run"):
        raise ValueError(f"traces: {traces!r}; allowed: summary, per_run")
    if not (isinstance(fa_target_per_hour, (int, float)) and fa_target_per_hour > 0):
        raise ValueError(f"fa_target_per_hour: {fa_target_per_hour!r}; allowed: a positive rate per hour")
    if not (isinstance(horizon_h, (int, float)) and horizon_h > 0):
        raise ValueError(f"horizon_h: {horizon_h!r}; allowed: a positive number of hours")
    horizon_s = float(horizon_h) * 3600.0
    paths = _prediction_paths(predictions)
    datasets = open_datasets(dataset)
    # every predictions file is checked before any scoring
    per_dataset = [[load_predictions(p, ds) for p in ps] for ds, ps in zip(datasets, _assign(datasets, paths, dataset))]
    os.makedirs(output_dir, exist_ok=True)
    labels = _labels(datasets) if len(datasets) > 1 else [datasets[0].name]
    all_metrics = []
    for ds, label, preds in zip(datasets, labels, per_dataset):
        folder = output_dir if len(datasets) == 1 else os.path.join(output_dir, ds.attrs["config_hash"])
        os.makedirs(folder, exist_ok=True)
        m = score_dataset(ds, preds, fa_target_per_hour, horizon_s)
        m["label"] = label
        detectors, comparisons = m["detectors"], m["comparisons"]
        figs = []
        if figures:
            from .plots import all_figures, detector_figures
            figs = all_figures(ds, run_table(ds, horizon_s=horizon_s), m, os.path.join(folder, "figures"), traces)
            figs += detector_figures(detectors, os.path.join(folder, "figures"), comparisons, ds.name)
        with open(os.path.join(folder, "metrics.json"), "w") as f:
            json.dump(m, f, indent=1)
        write_report(m, figs, folder)
        all_metrics.append(m)
        for line in headline(m):
            print(line)
        if len(m["leaderboard"]) > 1:
            print(leaderboard_line(m["leaderboard"]))
    if len(datasets) > 1:
        figs = []
        if figures:
            from .plots import roc_figure
            os.makedirs(os.path.join(output_dir, "figures"), exist_ok=True)
            figs = [roc_figure({m["label"]: m["roc"]["overall"] for m in all_metrics},
                               os.path.join(output_dir, "figures", "roc_comparison.png"))]
        with open(os.path.join(output_dir, "metrics.json"), "w") as f:
            json.dump({"datasets": all_metrics}, f, indent=1)
        # the comparison's report: the first dataset's figures, not its leaderboard
        first = {k: v for k, v in all_metrics[0].items() if k not in ("leaderboard", "detectors")}
        write_report(first, figs, output_dir, comparison=all_metrics)
    print(f"report: {os.path.join(output_dir, 'report.md')}")
    return all_metrics[0] if len(all_metrics) == 1 else {"datasets": all_metrics}


Traces = enum.Enum("Traces", [(v, v) for v in ("summary", "per_run")], module=__name__)


@dataclass
class EvaluateConfig:
    """Schema of ``conf/evaluate.yaml`` (registered as ``evaluate_schema``, first in its
    defaults list): types and choices checked when Hydra composes."""

    dataset: str = MISSING
    output_dir: str = MISSING
    figures: bool = MISSING
    traces: Traces = MISSING
    #: a predictions file or a list of them (str or list: typed Any, checked by evaluate)
    predictions: Any = None
    fa_target_per_hour: float = MISSING
    horizon_h: float = MISSING


ConfigStore.instance().store(name="evaluate_schema", node=EvaluateConfig)


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="evaluate")
@user_errors("drinseval", on_interrupt=lambda cfg: f"what {cfg.output_dir} holds may be incomplete")
def _hydra_main(cfg: DictConfig):
    check_keys(cfg, EvaluateConfig)
    if OmegaConf.is_missing(cfg, "dataset"):
        raise ValueError("dataset: missing; allowed: dataset=PATH, a shard file, a dataset "
                         "folder or a multirun folder")
    preds = cfg.predictions
    if isinstance(preds, ListConfig):
        preds = list(preds)
    evaluate(cfg.dataset, cfg.output_dir, cfg.figures, cfg.traces.name, preds, cfg.fa_target_per_hour,
             cfg.horizon_h)


def main():
    """The ``drinseval`` command: a bad value or path stops with one line on stderr."""
    run_hydra("drinseval", _hydra_main, schema=EvaluateConfig)


__all__ = ["score_detectors", "score_dataset", "evaluate", "Traces", "EvaluateConfig", "main"]


if __name__ == "__main__":  # pragma: no cover
    main()
