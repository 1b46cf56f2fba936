# Static at the paper's turntable site.
kind: moored
latitude_deg: 28.222
longitude_deg: 112.993
height_m: 0.0
heading_deg: 0.0
