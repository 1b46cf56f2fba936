# Every trajectory gets the same fault: by default a step of 0.2 deg/h on gyro1_x at
# 86400 s (FaultScenario's defaults). magnitude: deg/h for a gyro, µg for an
# accelerometer; faults.kind=ramp faults.ramp_s=… (default 600 s) for a ramp.
mode: single
