# The paper's Monte Carlo design (Table 2): each sensor × three magnitude classes,
# onset uniform in [24 h, 48 h]. balanced: trajectory i gets sensor i mod 12 and class
# (i div 12) mod 3; fault_fraction < 1 leaves that share of trajectories fault-free.
mode: paper_mc
sensors: [gyro1_x, gyro1_y, gyro1_z, gyro2_x, gyro2_y, gyro2_z,
          acc1_x, acc1_y, acc1_z, acc2_x, acc2_y, acc2_z]
gyro_classes_dph: [0.1, 0.2, 0.3]
acc_classes_ug: [1000.0, 2000.0, 3000.0]
onset_window_h: [24.0, 48.0]
fault_fraction: 1.0
assignment: balanced
sign: positive       # positive | random
kind: step
# the keys of faults=single, unused here: faults.sensor=… on this preset is refused by name
sensor: null
onset_s: null
magnitude: null
ramp_s: null       # kind=ramp: time to reach the full magnitude (null: 600 s)
