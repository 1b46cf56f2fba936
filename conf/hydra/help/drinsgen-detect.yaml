# `drinsgen-detect --help` (selected in detect.yaml). No $APP_CONFIG_GROUPS: the config
# directory is shared with drinsgen, whose groups do not apply here.
app_name: drinsgen-detect
header: |
  drinsgen-detect: run a fault detector over a stored drinsgen dataset and write its predictions.

  Usage: drinsgen-detect dataset=PATH detector=NAME [output=FILE]
         drinsgen-detect fit=true dataset=TRAIN detector=learned model=MODEL.joblib
         drinsgen-detect dataset=TEST detector=learned model=MODEL.joblib
         drinsgen-detect fit=true dataset=TRAIN val=VAL detector=sequence model=MODEL.pt
         drinsgen-detect fit=true dataset=TRAIN detector=window model=MODEL.json
footer: |
  A bad value or a missing dataset stops with one line (HYDRA_FULL_ERROR=1: traceback).
  Hydra's own flags: drinsgen-detect --hydra-help
template: |
  ${hydra.help.header}
  == Options ==
    dataset=PATH        a shard file or a dataset folder (required)
    detector=NAME       rnstf_bayes, stf_bayes, kf_bayes (the modified-Bayes test of that
                        filter; only the stored filter's), chi2, cusum (on the stored filter:
                        detection.chi2.variant / detection.cusum.variant must name it), learned
                        (a classifier on the filter's outputs), sequence (a causal TCN on z),
                        window (ruptures' window change-point score on z, detection only)
    output=FILE         predictions (HDF5; default predictions/<dataset>-<hash>-<detector>.h5)
    fit=true            fit learned, sequence or window on dataset, save it to model=FILE
    model=FILE          the fitted detector's file (.joblib, .pt, .json), required for those
    val=PATH            fit=true detector=sequence: the dataset its threshold is set on
    detection.chi2.*, detection.cusum.*, diagnosis.*
                        other settings than the dataset's own for the built-in detectors
    learned.classifier=logistic|hgb, learned.lag_s, learned.window_s, learned.settle_s,
    learned.threshold, learned.confirm_s, learned.max_rows, learned.seed
                        the learned detector (threshold and confirm_s also when applying)
    sequence.bin_s, sequence.channels, sequence.levels, sequence.kernel,
    sequence.crop_bins, sequence.crops_per_step, sequence.steps, sequence.learning_rate,
    sequence.false_alarm_per_h, sequence.seed
                        the sequence detector (when fitting)
    window.bin_s, window.width_s, window.false_alarm_per_h
                        the window detector (when fitting)
    batch=N, samples=N  trajectories and stored samples read at once (memory only)

  == Examples ==
    drinsgen-detect dataset=datasets/default detector=cusum
    drinsgen-detect fit=true dataset=datasets/train detector=learned model=evaluation/models/learned.joblib
    drinsgen-detect dataset=datasets/test detector=learned model=evaluation/models/learned.joblib

  ${hydra.help.footer}
