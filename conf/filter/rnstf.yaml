# The paper's residual-normalised strong tracking filter. Reasoning: docs/filter_choices.md
variant: rnstf        # kf | stf | rnstf
form: auto            # auto (square_root in float32, covariance in float64) | covariance | square_root
forgetting: 0.95      # ρ, the paper's range 0.95-0.995
weakening: 3.0        # β ≥ 1: fading only when the residuals exceed β R clearly
bias_walk_scale: 1.0  # × the IMU grade's bias random-walk density
level_arcsec: 5.0     # P0
heading_arcsec: 60.0
velocity_mps: 0.001
position_m: 1.0
height_m: 0.1
gyro_dph: 0.005       # the paper's Fig. 1 initial σ
acc_ug: 20.0
normalisation: auto   # auto (fault-free calibration run) or 9 weights Λ² to reuse
calibration_trajectories: 8
calibration_h: 3.0
calibration_skip_h: 1.0
