"""drinsgen: labelled fault datasets for redundant dual-axis rotational INS.

The package simulates two dual-axis rotational inertial navigation systems (DRINS) on
one ship, runs the residual-normalised strong tracking filter of the seed paper on the
geometric constraint between them, diagnoses inertial-sensor faults with the
modified-Bayes test, and streams everything into self-describing HDF5 shards.
"""

__version__ = "0.4.0"

#: Numerical version of the generator, part of every dataset's config hash: bumped whenever
#: the same configuration and seed would give different numbers (2: the compiled CPU
#: kernels, 0.2.0; 3: the filter kernel's block-wise transition and fused multiply-adds,
#: 0.3.0; 4: the per-step noise from counter-based Philox4x32-10 with Box-Muller, 0.4.0),
#: so a resumed run never completes a dataset with shards of another version.
DATA_VERSION = 4
