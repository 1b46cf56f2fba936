# A list of single faults: trajectory i gets cases[i mod len(cases)] (steps).
mode: cases
cases:
  - {sensor: gyro1_x, magnitude: 0.2, onset_s: 86400.0}
