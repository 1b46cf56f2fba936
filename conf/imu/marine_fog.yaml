# A fibre-optic-gyro marine grade, about three times noisier than the paper's IMU.
name: marine_fog
gyro_residual_bias_dph: 0.01
gyro_instability_dph: 0.01
gyro_correlation_s: 1800.0
gyro_arw_dpsh: 0.002
acc_residual_bias_ug: 50.0
acc_instability_ug: 50.0
acc_correlation_s: 1800.0
acc_noise_ug_per_sqrt_hz: 20.0
