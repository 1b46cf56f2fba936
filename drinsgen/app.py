"""The ``drinsgen`` Hydra application: one job generates one shard.

    drinsgen                                   # the default dataset (its shard 3-5 s once compiled)
    drinsgen experiment=paper_table2           # the paper's Monte Carlo
    drinsgen -m shard='range(0,8)' hydra/launcher=joblib   # 8 shards in parallel
"""

from __future__ import annotations

import logging
import os

import hydra
from omegaconf import DictConfig

from . import schema  # registers config_schema before Hydra composes; its Config names unknown keys
from .backend import set_threads
from .cli import run_hydra, user_errors
from .conf import CONFIG_DIR
from .config import build_run_config
from .pipeline import run_shard

log = logging.getLogger("drinsgen")


def _threads(requested: int) -> int:
    """Threads for this job (torch and the Numba kernels): all cores (in a SLURM job, the
    cores it was given), divided among the jobs a launcher runs at once."""
    if requested > 0:
        return requested
    cores = os.cpu_count() or 1
    # os.cpu_count() is the whole node's: on a shared node a SLURM job would oversubscribe
    # (four 1-CPU jobs with 2 threads each on a 2-core node: 3-5 s per shard against 0.7 s)
    slurm_cpus = os.environ.get("SLURM_CPUS_PER_TASK", "")
    if slurm_cpus.isdigit() and int(slurm_cpus) > 0:
        cores = int(slurm_cpus)
    parallel = 1
    try:
        from hydra.core.hydra_config import HydraConfig
        hc = HydraConfig.get()
        if hc.mode.name == "MULTIRUN":
            n_jobs = hc.launcher.get("n_jobs", None)
            if n_jobs is not None:
                parallel = cores if n_jobs < 0 else int(n_jobs)
    except Exception:  # not under Hydra, or a launcher without n_jobs
        pass
    return max(1, cores // max(1, parallel))


def generate(cfg: DictConfig):
    rc = build_run_config(cfg)
    torch_threads, kernels = set_threads(_threads(rc.threads), rc.backend)
    log.info("threads: %d for the compiled kernels, %d for PyTorch", kernels, torch_threads)
    if rc.task == "observability":
        from .observability import run_observability
        out = run_observability(rc)
        for s, row in out["final"].items():
            print(f"{s}: observability degree at the end: "
                  + ", ".join(f"{b} {v:.3g}" for b, v in row.items()))
        print(f"observability: {out['csv']}, {out['png']}")
        return out
    result = run_shard(rc)
    # the summary once, as a log line: on the console and in the job's log file (a SLURM
    # task's app.log), where a sweep's summaries are looked for
    log.info(result.summary())
    print(f"dataset: {result.path}")
    return result


def _left_behind(cfg: DictConfig) -> str:
    """After Ctrl-C: whether the shard's ``.partial`` file is still there (the shard writer
    removes it when a run is aborted, so it should not be)."""
    from .io.storage import shard_filename
    task = cfg.get("task", "generate")
    if getattr(task, "name", task) != "generate":  # an Enum member under the schema
        return "nothing was written"
    path = os.path.join(str(cfg.output_dir), shard_filename(int(cfg.shard)))
    if os.path.exists(path + ".partial"):
        return f"{path}.partial was left behind (incomplete: the next run replaces it)"
    if os.path.exists(path):
        return f"{path} is complete"
    return (f"{path} was not written and no {os.path.basename(path)}.partial is left (the shard "
            "writer removes it when a run is aborted); run the command again to generate it")


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="config")
@user_errors("drinsgen", on_interrupt=_left_behind)
def _hydra_main(cfg: DictConfig):
    generate(cfg)


def main():
    """The ``drinsgen`` command: a bad value stops with one line on stderr (the field, the
    value, what is allowed); ``HYDRA_FULL_ERROR=1`` gives the traceback instead."""
    run_hydra("drinsgen", _hydra_main, schema=schema.Config)


__all__ = ["generate", "main"]


if __name__ == "__main__":  # pragma: no cover
    main()
