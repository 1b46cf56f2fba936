# Geometric-constraint observation noise (1 σ) and the calibrated installation.
attitude_arcsec: 2.0   # attitude difference after encoder and mounting removal
velocity_mps: 0.005    # lever-arm-compensated horizontal velocity difference
position_m: 0.5        # horizontal position difference
height_m: 0.1          # each depth-gauge height
mounting_deg: [0.0, 0.0, 0.0]   # system 2's base relative to system 1's (known, removed)
lever_arm_m: [0.0, 0.0, 0.0]    # system 2's IMU relative to system 1's, body axes (m); fidelity=strapdown
