# Constant speed and heading with sea-wave sway (rotation about the IMU centre), at the
# paper's site; the sway periods (10 s, 8 s, 12 s) are ShipMotion's defaults.
kind: cruise
heading_deg: 45.0
speed_mps: 8.0
roll_amplitude_deg: 3.0
pitch_amplitude_deg: 1.5
yaw_amplitude_deg: 1.0
