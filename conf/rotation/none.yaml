# No rotation: a strapdown INS. Biases are not modulated (and not separable).
name: none
