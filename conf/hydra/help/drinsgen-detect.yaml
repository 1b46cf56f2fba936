# `drinsgen-detect --help` (selected in detect.yaml). No $APP_CONFIG_GROUPS: the config
# directory is shared with drinsgen, whose groups do not apply here.
app_name: drinsgen-detect
header: |
  drinsgen-detect: run a fault detector over a stored drinsgen dataset and write its predictions.

  Usage: drinsgen-detect dataset=PATH detector=NAME [output=FILE]
         drinsgen-detect fit=true dataset=TRAIN detector=learned model=MODEL.joblib
         drinsgen-detect dataset=TEST detector=learned model=MODEL.joblib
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
    output=FILE         predictions (HDF5; default predictions/<dataset>-<hash>-<detector>.h5)
    fit=true            fit the learned detector on dataset, save it to model=FILE
    model=FILE          the learned detector's joblib file (required with detector=learned)
    detection.chi2.*, detection.cusum.*, diagnosis.*
                        other settings than the dataset's own for the built-in detectors
    learned.classifier=logistic|hgb, learned.lag_s, learned.window_s, learned.settle_s,
    learned.threshold, learned.confirm_s, learned.max_rows, learned.seed
                        the learned detector (threshold and confirm_s also when applying)
    batch=N, samples=N  trajectories and stored samples read at once (memory only)

  == Examples ==
    drinsgen-detect dataset=datasets/default detector=cusum
    drinsgen-detect fit=true dataset=datasets/train detector=learned model=evaluation/models/learned.joblib
    drinsgen-detect dataset=datasets/test detector=learned model=evaluation/models/learned.joblib

  ${hydra.help.footer}
