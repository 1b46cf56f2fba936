# @package _global_
# Size `large` of a benchmark split: 2000 runs of 72 h at the tier's onset window, in 20
# shards of 100 (shard='range(0,20)', one multirun: joblib on a laptop, a SLURM array on a
# cluster), to tell detectors apart (datasets/README.md, "Which size"). The series are
# stored as for `full`; the raw observations as 10 s interval means (float32), which keeps
# a run at about a tenth of full's observations. The GLR test (Willsky & Jones) joins the
# tier's detectors in the pass: it needs the filter's innovations at every step, which the
# 10 s means do not keep (the mini and full splits keep their shipped configuration).
benchmark:
  size: large
  shards: 20
n_trajectories: 100         # per shard
batch_size: 100
detectors: [kf_bayes, stf_bayes, chi2, cusum, glr]
duration_h: 72.0
store:
  z_every_s: 10.0
  z_reduce: mean
dataset_name: ${benchmark.name}-${benchmark.split}-${benchmark.size}
