# A benchmark sweep: per faulty run a sensor (uniform over `sensors`, default all 12), a
# kind (uniform over `kinds`, default all seven), a magnitude log-uniform over the kind's
# range (default from well below the paper's detectability floor of about 0.063 deg/h up
# to its largest class), a random sign, an onset uniform in `onset_window_h`; a share
# 1 - fault_fraction of the runs stays fault-free. Units: deg/h and ug for the bias kinds
# (random_walk: the 1-sigma after one hour), ppm for sf_step, a factor on the white-noise
# density for noise. The ranges and the dwells of intermittent and spikes faults are
# FaultScenario's defaults (drinsgen/model/faults.py).
mode: sweep
onset_window_h: [12.0, 48.0]
fault_fraction: 0.8
