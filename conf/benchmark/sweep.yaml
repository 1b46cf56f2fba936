# @package _global_
# Benchmark tier `sweep`: seven fault kinds, magnitudes log-uniform from below the paper's
# detectability floor up to its largest class, random sign and sensor, 20 % fault-free;
# the paper's model otherwise (no unmodelled source). Card: datasets/cards/benchmark_sweep.md.
defaults:
  - override /faults: sweep
  - override /realism: none
  - override /trajectory: moored
benchmark:
  name: sweep
  version: 1
  seeds: {train: 2101, val: 2202, test: 2303}   # one per split: no stream shared
detectors: [kf_bayes, stf_bayes, chi2, cusum]
store:
  z_every_s: 1.0     # the raw observations at the filter rate
