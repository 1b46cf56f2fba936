"""The seed paper's reported figures (Table 2 and the headline), for side-by-side reports."""

#: mean diagnosis time (s) per sensor and class 1/2/3, and correct/total, from Table 2
TABLE2 = {
    "gyro1_x": ((1460.9, 672.0, 468.1), (30, 30)),
    "gyro1_y": ((1721.7, 631.8, 491.4), (29, 30)),
    "gyro1_z": ((1106.6, 659.5, 436.4), (30, 30)),
    "gyro2_x": ((1499.9, 750.6, 432.3), (30, 30)),
    "gyro2_y": ((1034.2, 696.9, 467.8), (30, 30)),
    "gyro2_z": ((1265.6, 451.7, 399.7), (28, 30)),
    "acc1_x": ((283.4, 240.4, 227.3), (30, 30)),
    "acc1_y": ((277.1, 239.5, 228.1), (30, 30)),
    "acc1_z": ((537.5, 272.4, 247.9), (30, 30)),
    "acc2_x": ((280.2, 242.3, 227.0), (30, 30)),
    "acc2_y": ((274.6, 239.8, 227.7), (30, 30)),
    "acc2_z": ((513.3, 281.6, 245.4), (30, 30)),
}
#: class means over the six gyros / six accelerometers
CLASS_MEANS = {"gyro": (1348.2, 643.8, 449.3), "acc": (360.0, 252.7, 233.9)}
CORRECT_RATE = 357 / 360
