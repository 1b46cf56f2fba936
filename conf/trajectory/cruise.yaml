# Constant speed and heading with sea-wave sway (rotation about the IMU centre).
kind: cruise
latitude_deg: 28.222
longitude_deg: 112.993
height_m: 0.0
heading_deg: 45.0
speed_mps: 8.0
roll_amplitude_deg: 3.0
roll_period_s: 10.0
pitch_amplitude_deg: 1.5
pitch_period_s: 8.0
yaw_amplitude_deg: 1.0
yaw_period_s: 12.0
