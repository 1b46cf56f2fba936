"""``drinseval dataset=PATH``: metrics.json, report.md and figures/*.png for a dataset.

PATH may hold several configurations (the jobs of a sweep): each is scored and one
comparison table and ROC plot across them is added, labelled by how their configs differ.
"""

from __future__ import annotations

import enum
import json
import os
from dataclasses import dataclass

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

from drinsgen.cli import run_hydra, user_errors
from drinsgen.conf import CONFIG_DIR

from drinsgen.io.data import open_datasets

from .metrics import compute_metrics, run_table
from .report import headline, write_report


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


def evaluate(dataset: str, output_dir: str, figures: bool = True, traces: str = "summary") -> dict:
    if traces not in ("summary", "per_run"):
        raise ValueError(f"traces: {traces!r}; allowed: summary, per_run")
    datasets = open_datasets(dataset)
    os.makedirs(output_dir, exist_ok=True)
    labels = _labels(datasets) if len(datasets) > 1 else [datasets[0].name]
    all_metrics = []
    for ds, label in zip(datasets, labels):
        folder = output_dir if len(datasets) == 1 else os.path.join(output_dir, ds.attrs["config_hash"])
        os.makedirs(folder, exist_ok=True)
        m = compute_metrics(ds)
        m["label"] = label
        figs = []
        if figures:
            from .plots import all_figures
            figs = all_figures(ds, run_table(ds), m, os.path.join(folder, "figures"), traces)
        with open(os.path.join(folder, "metrics.json"), "w") as f:
            json.dump(m, f, indent=1)
        write_report(m, figs, folder)
        all_metrics.append(m)
        for line in headline(m):
            print(line)
    if len(datasets) > 1:
        figs = []
        if figures:
            from .plots import roc_figure
            os.makedirs(os.path.join(output_dir, "figures"), exist_ok=True)
            figs = [roc_figure({m["label"]: m["roc"]["overall"] for m in all_metrics},
                               os.path.join(output_dir, "figures", "roc_comparison.png"))]
        with open(os.path.join(output_dir, "metrics.json"), "w") as f:
            json.dump({"datasets": all_metrics}, f, indent=1)
        write_report(all_metrics[0], figs, output_dir, comparison=all_metrics)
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


ConfigStore.instance().store(name="evaluate_schema", node=EvaluateConfig)


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="evaluate")
@user_errors("drinseval")
def _hydra_main(cfg: DictConfig):
    if OmegaConf.is_missing(cfg, "dataset"):
        raise ValueError("dataset: missing; allowed: dataset=PATH, a shard file, a dataset "
                         "folder or a multirun folder")
    evaluate(cfg.dataset, cfg.output_dir, cfg.figures, cfg.traces.name)


def main():
    """The ``drinseval`` command: a bad value or path stops with one line on stderr."""
    run_hydra("drinseval", _hydra_main)


if __name__ == "__main__":  # pragma: no cover
    main()
