"""drinsgen: labelled fault datasets for redundant dual-axis rotational INS.

The package simulates two dual-axis rotational inertial navigation systems (DRINS) on
one ship, runs the residual-normalised strong tracking filter of the seed paper on the
geometric constraint between them, diagnoses inertial-sensor faults with the
modified-Bayes test, and streams everything into self-describing HDF5 shards.
"""

__version__ = "0.1.0"
