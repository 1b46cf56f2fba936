# The paper's residual-normalised strong tracking filter: FilterSettings' defaults
# (drinsgen/estimation/filter.py; forgetting ρ 0.95 in the paper's 0.95-0.995, weakening
# β 3, Λ learnt from a fault-free calibration run). Reasoning: docs/filter_choices.md
