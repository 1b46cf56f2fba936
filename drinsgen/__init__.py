"""drinsgen: labelled fault datasets for redundant dual-axis rotational INS.

The package simulates two dual-axis rotational inertial navigation systems (DRINS) on
one ship, runs the residual-normalised strong tracking filter of the seed paper on the
geometric constraint between them, diagnoses inertial-sensor faults with the
modified-Bayes test, and streams everything into self-describing HDF5 shards.

The stages are subpackages: :mod:`drinsgen.model` (what defines the data),
:mod:`drinsgen.truth` (what really happens), :mod:`drinsgen.estimation` (what the
navigation computer runs), :mod:`drinsgen.io` (the format and its reader),
:mod:`drinsgen.kernels` (the compiled CPU kernels, chosen by :mod:`drinsgen.backend`) and
:mod:`drinsgen.evaluate` (scoring); :mod:`drinsgen.pipeline` runs them for one shard and
:mod:`drinsgen.app` is the ``drinsgen`` command.
"""

__version__ = "0.10.0"

#: Numerical version of the generator, part of every dataset's config hash: bumped whenever
#: the same configuration and seed would give different numbers (2: the compiled CPU
#: kernels, 0.2.0; 3: the filter kernel's block-wise transition and fused multiply-adds,
#: 0.3.0; 4: the per-step noise from counter-based Philox4x32-10 with Box-Muller, 0.4.0; 5: every shard holds the observations, the
#: innovation covariance and the records of its detectors, 0.6.0: the same verdicts; 6:
#: each run's fault kind in ``/labels/fault_kind``, and the unmodelled error sources, 0.7.0:
#: with none on, the same arrays),
#: so a resumed run never completes a dataset with shards of another version.  0.8.0 kept
#: 6: its new numbers came with keys of their own in the hash (``filter.form=square_root``,
#: the float32 default, and ``filter.unseen_bias_sums``, synchronous rotation).  7 (0.8.1):
#: the model's small matrix products in a fixed order (:mod:`drinsgen.model.batched`), the
#: same bits on every CPU, where MKL's had rounded differently on an AMD and an Intel one.
#: 8 (0.9.0): every detector's record holds its statistic's maximum per stored interval
#: (``statistic_max``, what the scorer's time-matched windows and restart protocol read),
#: the configured filter's modified-Bayes test always has a record, and the CUSUM restarts
#: after each alarm (Page's repeated test); the filters and verdicts of the Bayes tests
#: are unchanged.
DATA_VERSION = 8
#: the first release that made data of :data:`DATA_VERSION` (every release since makes the same)
DATA_VERSION_SINCE = "0.9.0"
