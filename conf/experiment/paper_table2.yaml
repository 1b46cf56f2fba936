# @package _global_
# The paper's Monte Carlo (Table 2): 12 sensors × 3 magnitude classes × 10 runs = 360,
# onset uniform in [24 h, 48 h], 72 h of navigation each.
defaults:
  - override /faults: paper_mc
dataset_name: paper_table2
n_trajectories: 360
duration_h: 72.0
batch_size: 360
