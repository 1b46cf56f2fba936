# @package _global_
# Benchmark tier `paper`: the paper's Monte Carlo design (every sensor x three magnitude
# classes, onsets in [24 h, 48 h] of 72 h) with a fault-free share, on the paper's model.
# Use with a split and a size: drinsgen benchmark=paper split=test size=mini.
# Card: datasets/cards/benchmark_paper.md; manifests: datasets/manifests/.
defaults:
  - override /faults: paper_mc
  - override /realism: none
  - override /trajectory: moored
benchmark:
  name: paper
  version: 1
  seeds: {train: 1101, val: 1202, test: 1303}   # one per split: no stream shared
faults:
  fault_fraction: 0.8
detectors: [kf_bayes, stf_bayes, chi2, cusum]
store:               # the series every 60 s (the default), and
  z_every_s: 1.0     # the raw observations at the filter rate
