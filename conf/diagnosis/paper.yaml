# Modified-Bayes diagnosis with a confirmation stage. Reasoning: docs/filter_choices.md
window_s: 60.0          # N, sliding window of estimates
confirm_s: 160.0        # M, confirmation time
threshold: 100.0        # one value or 12 (sensor order); the paper: 100
sigma0_gyro_dph: 0.006  # σ_0, no-fault spread of the gyro drift estimates
sigma0_acc_ug: 80.0     # σ_0, no-fault spread of the accelerometer bias estimates
