# Classical 16-position dual-axis scheme (outer axis X fixed in the base, inner axis Z
# fixed in the IMU). 180° flips at 10 °/s (18 s) then 60 s stops: 78 s a position,
# 1248 s a cycle. System 2 runs the same table offset_s (120 s) later. The angle, rate,
# stop, axes and offset are RotationSettings' defaults (drinsgen/model/rotation.py).
name: sixteen
sequence: [Z+, X-, Z+, X-, X-, Z+, X-, Z+, Z-, X+, Z-, X+, X+, Z-, X+, Z-]
