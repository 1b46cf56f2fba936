# drinsgen-detect / python -m drinsgen.detection: run a detector over a stored dataset.
defaults:
  - detect_schema           # types and choices (drinsgen/detection/app.py)
  - override hydra/job_logging: console   # no log file (conf/hydra/job_logging)
  - override hydra/help: drinsgen-detect
  - _self_

dataset: ???                # a shard file or a dataset folder (one configuration)
detector: ???               # rnstf_bayes, stf_bayes, kf_bayes, chi2, cusum, learned, sequence, window (glr: in the pass only)
# The other keys default to DetectConfig's (drinsgen/detection/app.py): output (default
# predictions/<dataset name>-<config hash>-<detector>.h5); fit=true fits learned, sequence
# or window on dataset and saves it to model (the fitted detector's file: .joblib learned,
# .pt sequence, .json window); val: the validation dataset fit=true detector=sequence sets
# its threshold on; batch: trajectories read at once (memory only); samples: stored
# samples read at once (default about 5e5 / batch).
#
# detection.chi2.*, detection.cusum.* and diagnosis.* (unset: the settings the dataset was
# generated with, its stored config) put other values over the built-in detectors'.
# learned.* (drinsgen/detection/learned.py: classifier logistic | hgb, lag_s, window_s,
# settle_s, threshold, confirm_s, max_rows, seed), sequence.* (the TCN on z,
# drinsgen/detection/sequence.py) and window.* (ruptures on z, drinsgen/detection/window.py):
# unset, their dataclasses' defaults when fitting; the fitted model's when applying (then
# only learned.threshold and learned.confirm_s may be given).

hydra:
  job:
    chdir: false
  # no record of its own (no .hydra/, no app.log) and no run folder: a run writes only what
  # it is asked for, nothing in the current folder ("." exists, so Hydra creates nothing)
  output_subdir: null
  run:
    dir: .
