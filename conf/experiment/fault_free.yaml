# @package _global_
# False-alarm check: fault-free 72 h runs at the paper's threshold.
defaults:
  - override /faults: none
dataset_name: fault_free
n_trajectories: 100
duration_h: 72.0
