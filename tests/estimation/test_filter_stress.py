"""The filters under stress: nothing may stop a run, patch its covariance or produce a NaN.

Each case runs the filter on the error-state truth the way the pipeline does (Λ from a
fault-free calibration run, chunk by chunk) and checks, at every step, finite outputs and
positive variances of θ̂ and S, and at every chunk end a valid P: U upper triangular with a
positive diagonal in the square-root form, P symmetric with positive eigenvalues in the
covariance form, and no variance reset.  The cases are those that broke the covariance
form in float32: faults of the largest class before the filter has converged, a fault in
every sensor from the start, steps replayed (the same observation twice), synchronous
rotation (the common modes weakly observable), a long run with faults early, a large batch.

The suite runs small by default (B = 24, hours instead of days); ``DRINSGEN_STRESS=full``
runs the sizes of the specification (B = 4000, the long case 30 h), which take hours here.
"""

import os

import pytest
import torch
from conftest import run_config

from drinsgen.estimation.filter import VARIANTS, StrongTrackingFilter
from drinsgen.model.nominal import NominalModel
from drinsgen.pipeline import normalisation_for
from drinsgen.truth.error_state import TruthSimulator

FULL = os.environ.get("DRINSGEN_STRESS") == "full"
B = 4000 if FULL else 24

#: name: (overrides, duration_h, the first steps replayed)
CASES = {
    # the largest class of the paper, gyros and accelerometers alike, at 300 s
    "largest_fault_at_300s": (("faults=paper_mc", "faults.gyro_classes_dph=[0.3]",
                               "faults.acc_classes_ug=[3000.0]",
                               "faults.onset_window_h=[0.0833,0.0834]"), 1.0, False),
    # every sensor faulty from the first minute, the filter's start-up fading included
    "fault_in_each_sensor_at_start": (("faults=paper_mc", "faults.onset_window_h=[0.0,0.01]"),
                                      1.0, False),
    # the first two steps filtered twice (a warm-up that replays them, a repeated record)
    "replayed_steps": (("faults=paper_mc", "faults.onset_window_h=[0.05,0.1]"), 1.0, True),
    "synchronous_rotation": (("rotation.offset_s=0", "faults=single", "faults.sensor=gyro1_z",
                              "faults.magnitude=-0.3", "faults.onset_s=1800"), 2.0, False),
    "long_run_faults_at_1_to_2h": (("faults=paper_mc", "faults.onset_window_h=[1.0,2.0]"),
                                   30.0 if FULL else 4.0, False),
}
#: (dtype, form, variants): float32's default form with every variant; float64's default
#: and the square-root form in float64 with the paper's filter (every variant when full)
FORMS = [(torch.float32, "auto", VARIANTS), (torch.float64, "auto", VARIANTS if FULL else ("rnstf",)),
         (torch.float64, "square_root", VARIANTS if FULL else ("rnstf",))]
RUNS = [(case, variant, dtype, form) for dtype, form, variants in FORMS
        for variant in variants for case in CASES]


def _check_state(filt, where):
    assert int(filt.variance_resets.sum()) == 0, f"variance reset {where}"
    x, C = filt.x, filt.C
    assert bool(torch.isfinite(x).all()) and bool(torch.isfinite(C).all()), f"not finite {where}"
    if filt.form.name == "square_root":
        assert float(torch.tril(C, -1).abs().max()) == 0.0, f"U not triangular {where}"
        assert float(torch.diagonal(C, dim1=-2, dim2=-1).min()) > 0.0, f"U singular {where}"
    else:
        assert torch.equal(C, C.transpose(-1, -2)), f"P not symmetric {where}"
        assert float(torch.linalg.eigvalsh(C.double()).min()) > 0.0, f"P not SPD {where}"


def _check_outputs(out, where):
    for name in ("theta", "residual", "fading", "theta_var", "innovation_var", "nis"):
        v = getattr(out, name)
        assert bool(torch.isfinite(v).all()), f"{name} not finite {where}"
    assert float(out.theta_var.min()) > 0.0 and float(out.innovation_var.min()) > 0.0, where


def _filter_run(overrides, duration_h, dtype, form, variant, output_dir, replay=False):
    name = "float32" if dtype == torch.float32 else "float64"
    rc = run_config(f"duration_h={duration_h}", f"dtype={name}", f"filter.form={form}",
                    f"filter.variant={variant}", "seed=47", "filter.calibration_h=2.0",
                    *overrides, output_dir=str(output_dir))
    nominal = NominalModel(rc.scenario)
    weights = normalisation_for(rc)  # Λ from the fault-free calibration run, as the pipeline's
    truth = TruthSimulator(rc.scenario, range(B), steps=rc.implementation.truth)
    filt = StrongTrackingFilter(rc.filter, nominal, B, dtype, weights=weights,
                                form_type=rc.implementation.filter)
    for k, chunk in enumerate(nominal.chunks()):
        _, z = truth.step_chunk(chunk, keep_truth=False)
        if replay and k == 0:  # the first steps twice, as a warm-up that replays them would
            filt.run(chunk.phi[:2], z[:, :2])
        out = filt.run(chunk.phi, z, keep_theta_var=True)
        where = f"in chunk {k} ({variant}, {dtype}, {filt.form.name})"
        _check_outputs(out, where)
        _check_state(filt, where)
    return filt, out


@pytest.mark.slow
@pytest.mark.parametrize("case,variant,dtype,form", RUNS,
                         ids=lambda v: str(v).replace("torch.", ""))
def test_filter_survives(case, variant, dtype, form, tmp_path):
    overrides, duration_h, replay = CASES[case]
    _filter_run(overrides, duration_h, dtype, form, variant, tmp_path, replay)
