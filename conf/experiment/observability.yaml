# @package _global_
# The paper's Fig. 1: observability degree of system 1's biases, VP versus AVP observation,
# from the filter's initial σ of the biases (the paper's: 0.005 deg/h, 20 µg, FilterSettings'
# defaults).
defaults:
  - override /faults: none
task: observability
dataset_name: observability
duration_h: 72.0
