# Four-position single-axis indexing about Z: modulates the x and y sensors only
# (180° flips at 10 °/s, 60 s stops: RotationSettings' defaults).
name: single_axis
sequence: [Z+, Z+, Z-, Z-]
