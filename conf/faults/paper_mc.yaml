# The paper's Monte Carlo design (Table 2): each sensor × three magnitude classes
# (0.1, 0.2, 0.3 deg/h; 1000, 2000, 3000 µg), onset uniform in [24 h, 48 h], a positive
# step. balanced: trajectory i gets sensor i mod 12 and class (i div 12) mod 3;
# fault_fraction < 1 leaves that share of trajectories fault-free. All but the mode are
# FaultScenario's defaults (drinsgen/model/faults.py).
mode: paper_mc
