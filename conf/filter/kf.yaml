# The plain Kalman filter, with the RN-STF's other settings.
variant: kf
