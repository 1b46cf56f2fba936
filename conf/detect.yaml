# drinsgen-detect / python -m drinsgen.detection: run a detector over a stored dataset.
defaults:
  - detect_schema           # types and choices (drinsgen/detection/app.py)
  - override hydra/job_logging: console   # no log file (conf/hydra/job_logging)
  - override hydra/help: drinsgen-detect
  - _self_

dataset: ???                # a shard file or a dataset folder (one configuration)
detector: ???               # rnstf_bayes, stf_bayes, kf_bayes, chi2, cusum, learned, sequence, window (glr: in the pass only)
output: null                # predictions file; null: predictions/<dataset name>-<config hash>-<detector>.h5
fit: false                  # true: fit learned, sequence or window on dataset and save it to model
model: null                 # the fitted detector's file: .joblib (learned), .pt (sequence), .json (window)
val: null                   # fit=true detector=sequence: the validation dataset its threshold is set on
batch: 256                  # trajectories read at once (memory only)
samples: null               # stored samples read at once; null: about 5e5 / batch

# null: the settings the dataset was generated with (its stored config)
detection:
  chi2: {variant: null, window_s: null, false_alarm_per_h: null, isolation_lag_s: null}
  cusum: {variant: null, drift_sigma: null, threshold_sigma_s: null, settle_s: null}
diagnosis: {window_s: null, confirm_s: null, threshold: null, sigma0_gyro_dph: null, sigma0_acc_ug: null}

# the learned detector (drinsgen/detection/learned.py); null: its defaults when fitting,
# the fitted model's when applying (then only threshold and confirm_s may be given)
learned:
  classifier: null          # logistic (default) | hgb
  lag_s: null               # change of the estimates over this lag (600 s)
  window_s: null            # trailing mean of the NIS and the fading factor (600 s)
  settle_s: null            # no training or alarm before this (1800 s)
  threshold: null           # alarm at P(fault) above this (0.5)
  confirm_s: null           # the statistic is the minimum over this long (0 s)
  max_rows: null            # at most this many training samples (500000)
  seed: null

# the sequence model on z (drinsgen/detection/sequence.py) and the ruptures window detector
# on z (drinsgen/detection/window.py); null: their defaults; fixed when fitted
sequence: {bin_s: null, channels: null, levels: null, kernel: null, crop_bins: null,
           crops_per_step: null, steps: null, learning_rate: null, false_alarm_per_h: null,
           seed: null}
window: {bin_s: null, width_s: null, false_alarm_per_h: null}

hydra:
  job:
    chdir: false
  # no record of its own (no .hydra/, no app.log) and no run folder: a run writes only what
  # it is asked for, nothing in the current folder ("." exists, so Hydra creates nothing)
  output_subdir: null
  run:
    dir: .
