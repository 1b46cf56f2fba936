# @package _global_
# The paper's Fig. 1: observability degree of system 1's biases, VP versus AVP observation.
defaults:
  - override /faults: none
task: observability
dataset_name: observability
duration_h: 72.0
filter:
  gyro_dph: 0.005   # the paper's initial σ for Fig. 1
  acc_ug: 20.0
