# Geometric-constraint observation noise (1 σ) and the calibrated installation:
# ObservationNoise's defaults (drinsgen/model/observation.py) and no mounting rotation or
# lever arm between the two systems (drinsgen/model/scenario.py).
