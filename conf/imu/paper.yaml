# The paper's Table 1: laser gyro + quartz accelerometer.
name: paper
gyro_residual_bias_dph: 0.003     # left after the 6 h fine alignment (random constant)
gyro_instability_dph: 0.003       # bias stability, first-order Gauss-Markov σ
gyro_correlation_s: 3600.0
gyro_arw_dpsh: 0.0005
acc_residual_bias_ug: 20.0
acc_instability_ug: 20.0
acc_correlation_s: 3600.0
acc_noise_ug_per_sqrt_hz: 10.0
noise: true                       # false: deterministic errors only
