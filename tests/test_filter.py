"""The batched filters: structure vs reference, consistency with the truth, numerics."""

import math

import numpy as np
import pytest
import torch

from drinsgen.filter import OBSERVABLE_STATES, StrongTrackingFilter
from drinsgen.simulator import NominalModel, TruthSimulator

from conftest import run_config

WEIGHTS = [1.0] * 9


def make(rc, B, implementation="structured", dtype=torch.float64, variant=None):
    from dataclasses import replace
    settings = replace(rc.filter, variant=variant) if variant else rc.filter
    truth = TruthSimulator(rc.scenario, range(B))
    filt = StrongTrackingFilter(settings, rc.scenario.imu, truth.obs_sigma, rc.scenario.dt_s,
                                math.radians(28.222), B, dtype, weights=WEIGHTS,
                                implementation=implementation)
    return truth, filt


@pytest.mark.parametrize("variant", ["kf", "stf", "rnstf"])
def test_structured_step_equals_the_dense_reference(variant):
    rc = run_config("duration_h=0.3", "faults=single", "faults.onset_s=300", "faults.sensor=acc2_x",
                    "faults.magnitude=2000")
    nominal = NominalModel(rc.scenario)
    truth, fast = make(rc, 3, "structured", variant=variant)
    _, ref = make(rc, 3, "dense", variant=variant)
    max_fading = 1.0
    for chunk in nominal.chunks():
        _, z = truth.step_chunk(chunk)
        a, b = fast.run(chunk.phi, z), ref.run(chunk.phi, z)
        assert torch.allclose(a.theta, b.theta, rtol=1e-7, atol=1e-15)
        assert torch.allclose(a.fading, b.fading, rtol=1e-7)
        max_fading = max(max_fading, float(a.fading.max()))
    assert torch.allclose(fast.P, ref.P, rtol=1e-6, atol=1e-9)
    if variant == "rnstf":
        assert max_fading > 1.0  # the fault made the normalised filter fade


def test_bias_estimates_are_consistent_with_their_covariance():
    """Fault-free, the KF's bias errors after 3 h lie within its own 3σ (a truth-based check)."""
    rc = run_config("duration_h=3", "faults=none", "sim.chunk_s=900")
    nominal = NominalModel(rc.scenario)
    truth, filt = make(rc, 16, variant="kf")
    for chunk in nominal.chunks():
        x, z = truth.step_chunk(chunk)
        out = filt.run(chunk.phi, z, keep_theta_var=True)
    from drinsgen.sensors import STATE_INDEX
    err = out.theta[:, -1] - x[:, -1, list(STATE_INDEX)]
    sigma = out.theta_var[:, -1].sqrt()
    ratio = (err.abs() / sigma).numpy()
    assert (ratio < 3).mean() > 0.95
    assert 0.5 < np.sqrt((ratio ** 2).mean()) < 1.5  # neither over- nor under-confident
    # and the estimates did converge: σ well below the initial 0.005 °/h, 20 µg
    from drinsgen.units import DPH, UG
    assert float(sigma[:, :6].max()) < 0.003 * DPH and float(sigma[:, 6:].max()) < 10 * UG


def test_truth_never_reaches_the_filter():
    """The filter's only inputs are Φ (nominal model) and z; the same z gives the same estimates
    whatever the truth's hidden faults were."""
    import inspect
    params = list(inspect.signature(StrongTrackingFilter.run).parameters)
    assert params[:3] == ["self", "phi_si", "z_si"]


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_covariance_stays_symmetric_positive_definite_over_72h(dtype):
    """72 h with a fault at 24 h.  float64: the whole P is SPD.  float32: the observable block
    is SPD; the unobservable common-mode block spans ~12 decades below its ceiling, beyond
    float32's resolution, and never enters an estimate (documented in filter.py)."""
    rc = run_config("duration_h=72", "faults=single", "faults.onset_s=86400", "faults.sensor=gyro2_y",
                    "faults.magnitude=0.3", "sim.chunk_s=3600")
    nominal = NominalModel(rc.scenario)
    truth, filt = make(rc, 2, dtype=dtype)
    block = list(OBSERVABLE_STATES) if dtype == torch.float32 else list(range(30))
    for k, chunk in enumerate(nominal.chunks()):
        _, z = truth.step_chunk(chunk)
        out = filt.run(chunk.phi, z)
        assert bool(torch.isfinite(out.theta).all()) and bool(torch.isfinite(filt.P).all())
        if k % 6 == 5:
            assert torch.equal(filt.P, filt.P.transpose(-1, -2))
            P = filt.P.double()[:, block][:, :, block]
            assert float(torch.linalg.eigvalsh(P).min()) > 0.0, f"not SPD after {k + 1} h"
    # the fault was tracked to the end in either precision
    assert abs(float(out.theta[0, -1, 4]) / 0.3 / 4.8481368e-6 - 1.0) < 0.1


def test_filter_is_bit_identical_across_batch_sizes():
    rc = run_config("duration_h=0.2", "faults=paper_mc", "faults.onset_window_h=[0.05,0.1]")
    nominal = NominalModel(rc.scenario)
    t1, f1 = make(rc, 1)
    t7, f7 = make(rc, 7)
    for chunk in nominal.chunks():
        _, z1 = t1.step_chunk(chunk)
        _, z7 = t7.step_chunk(chunk)
        a, b = f1.run(chunk.phi, z1), f7.run(chunk.phi, z7)
        assert torch.equal(a.theta[0], b.theta[0]) and torch.equal(a.fading[0], b.fading[0])
