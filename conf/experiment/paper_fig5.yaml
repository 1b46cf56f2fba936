# @package _global_
# The paper's Fig. 5: six single faults at 24 h (gyro 0.2 deg/h, accel 2000 µg), stored
# every 5 s so that the diagnosis-function traces around the onset can be plotted.
defaults:
  - override /faults: cases
dataset_name: paper_fig5
n_trajectories: 6
duration_h: 25.0
store:
  every_s: 5.0
faults:
  cases:
    - {sensor: gyro1_x, magnitude: 0.2, onset_s: 86400.0}
    - {sensor: gyro1_z, magnitude: 0.2, onset_s: 86400.0}
    - {sensor: gyro2_y, magnitude: 0.2, onset_s: 86400.0}
    - {sensor: acc1_x, magnitude: 2000.0, onset_s: 86400.0}
    - {sensor: acc2_y, magnitude: 2000.0, onset_s: 86400.0}
    - {sensor: acc2_z, magnitude: 2000.0, onset_s: 86400.0}
