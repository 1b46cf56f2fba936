# drinseval / python -m drinsgen.evaluate: score a drinsgen dataset.
defaults:
  - evaluate_schema         # types and choices (drinsgen/evaluate/app.py)
  - override hydra/job_logging: console   # no log file (conf/hydra/job_logging)
  - override hydra/help: drinseval
  - _self_

dataset: ???                # a shard file, a dataset folder or a multirun folder
output_dir: ${hydra:runtime.cwd}/evaluation/${now:%Y-%m-%d_%H-%M-%S}
figures: true
traces: summary           # summary (a few runs in one figure) | per_run (one PNG per fault run)
fa_target_per_hour: 0.01  # r*: the false-alarm rate (per hour) at which the leaderboard reads detection
horizon_h: 4.0            # H: detections within H after the onset; the time-matched windows' length
# predictions=FILE or [A,B] (default none): predictions files of your own detectors (.h5/.hdf5/.npz/.csv)

hydra:
  job:
    chdir: false
  # no record of its own (no .hydra/, no app.log) and no run folder: a run writes only what
  # it is asked for, nothing in the current folder ("." exists, so Hydra creates nothing)
  output_subdir: null
  run:
    dir: .
