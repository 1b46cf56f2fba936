# No rotation: a strapdown INS. Biases are not modulated (and not separable).
name: none
sequence: []
rate_dps: 10.0
stop_s: 60.0
offset_s: 120.0
