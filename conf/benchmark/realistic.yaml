# @package _global_
# Benchmark tier `realistic`: the sweep of fault kinds on a cruising ship with every error
# source the filter does not model (realism=marine; docs/error_sources.md).
# Card: datasets/cards/benchmark_realistic.md.
defaults:
  - override /faults: sweep
  - override /realism: marine
  - override /trajectory: cruise
benchmark:
  name: realistic
  version: 1
  seeds: {train: 3101, val: 3202, test: 3303}   # one per split: no stream shared
detectors: [kf_bayes, stf_bayes, chi2, cusum]
store:
  z_every_s: 1.0     # the raw observations at the filter rate
