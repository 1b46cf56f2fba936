"""Compile the kernels the suite uses into Numba's cache, in two processes side by side.

``tests/conftest.py`` runs this before a parallel session (pytest-xdist) starts its
workers.  From an empty cache the two groups take about a minute side by side on the
2-core development machine (0.8.3; 0.8.2's kernels took three times as long), and a worker
that needs a kernel another is compiling waits for it
(:func:`drinsgen.kernels.compiler.serialised_compilation`); the two groups here have no
kernel in common, so both compile at once, and the workers then only load them.  A group
is the smallest runs that call its kernels as the package calls them (so the signatures are
those the tests ask for); with the kernels cached it takes a few seconds.

``python tests/compile_kernels.py GROUP`` compiles one group.
"""

import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
SHORT = ["n_trajectories=2", "duration_h=0.2", "faults=none", "filter.calibration_h=0.3",
         "filter.calibration_skip_h=0.1", "filter.calibration_trajectories=2"]


def _pipelines():
    """The covariance filter (float64, its shared-gain entry too), the truth, diagnosis,
    strapdown and unmodelled-error kernels: through the pipeline."""
    from conftest import run_config

    from drinsgen.pipeline import run_shard
    for extra in ([], ["fidelity=strapdown"], ["realism=marine", "trajectory=cruise", "detectors=[cusum]"]):
        with tempfile.TemporaryDirectory() as out:
            run_shard(run_config(*SHORT, *extra, output_dir=out))
    # a plain Kalman filter over more than one tile: its batch shares one gain
    with tempfile.TemporaryDirectory() as out:
        run_shard(run_config("n_trajectories=17", *(s for s in SHORT if not s.startswith("n_traj")),
                             "detectors=[kf_bayes]", output_dir=out))


def _square_root_filters():
    """The square-root filter in float32 and float64 and the GLR test's kernels, on zero
    observations: no truth, no
    calibration, and the unseen bias sums (a covariance-form run the filter makes first)
    found by the eager path, so that this group needs none of the other group's kernels."""
    import numpy as np
    import torch
    from conftest import run_config

    from drinsgen.estimation.filter import StrongTrackingFilter, unseen_bias_sums
    from drinsgen.estimation.filter_kernel import CompiledSquareRoot
    from drinsgen.model.nominal import NominalModel
    rc = run_config(*SHORT, "filter.form=square_root")
    nominal = NominalModel(rc.scenario)
    unseen_bias_sums(nominal, rc.filter)  # cached for the filters below
    chunk = next(iter(nominal.chunks()))
    for dtype in (torch.float32, torch.float64):
        filt = StrongTrackingFilter(rc.filter, nominal, 2, dtype, weights=np.ones(9),
                                    form_type=CompiledSquareRoot)
        filt.run(chunk.phi, torch.zeros(2, chunk.phi.shape[0], 9, dtype=torch.float64))
    # and the GLR test's three kernels, on the same chunk
    from drinsgen.estimation.glr import COMPILED, JumpGlr, KalmanGains, bias_signatures
    gains = KalmanGains(rc.filter, nominal, step=COMPILED.gains)
    phi, K, L = gains.run(chunk.phi[:60])
    JumpGlr(bias_signatures(gains.filter), 30, 2, onset_every=10, step=COMPILED.bank).update(
        phi, gains.h, K, L, torch.zeros(2, 60, 9, dtype=torch.float64))


GROUPS = {"pipelines": _pipelines, "square_root_filters": _square_root_filters}


def start() -> list:
    """Every group in its own process, started side by side; returns the processes."""
    return [subprocess.Popen([sys.executable, __file__, name], cwd=HERE,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            for name in GROUPS]


if __name__ == "__main__":
    sys.path.insert(0, HERE)
    GROUPS[sys.argv[1]]()
