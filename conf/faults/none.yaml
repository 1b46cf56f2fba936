# No fault: FaultScenario's default mode (drinsgen/model/faults.py).
