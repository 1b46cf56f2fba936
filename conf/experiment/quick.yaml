# @package _global_
# A small smoke dataset (used by the tests and the README).
dataset_name: quick
n_trajectories: 36
duration_h: 2.0
faults:
  onset_window_h: [1.0, 1.5]
