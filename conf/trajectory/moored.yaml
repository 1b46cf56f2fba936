# Static at the paper's turntable site: ShipMotion's defaults (drinsgen/model/trajectory.py).
