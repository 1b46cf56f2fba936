# Four-position single-axis indexing about Z: modulates the x and y sensors only.
name: single_axis
sequence: [Z+, Z+, Z-, Z-]
angle_deg: 180.0
rate_dps: 10.0
stop_s: 60.0
outer_axis: x
inner_axis: z
offset_s: 120.0
