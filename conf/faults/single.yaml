# Every trajectory gets the same fault. magnitude: deg/h for a gyro, µg for an accelerometer.
mode: single
sensor: gyro1_x
onset_s: 86400.0
magnitude: 0.2
kind: step          # step | ramp
ramp_s: 600.0       # ramp only: time to reach the full magnitude
