"""Physics of the error-state simulator, each against an independent result."""

import math

import numpy as np
import pytest
import torch
from conftest import run_config, stages

from drinsgen.model import earth
from drinsgen.model.nominal import NominalModel
from drinsgen.model.units import DPH, UG
from drinsgen.truth.error_state import TruthSimulator

DETERMINISTIC = ["imu.noise=false", "imu.gyro_residual_bias_dph=0", "imu.acc_residual_bias_ug=0",
                 "initial.level_arcsec=0", "initial.heading_arcsec=0", "initial.velocity_mps=0",
                 "initial.position_m=0", "initial.height_m=0"]


def truth_series(rc, indices=(0,), every=60):
    """True joint error states (B, T, 30) every ``every`` steps, and their times."""
    nominal = NominalModel(rc.scenario)
    truth = TruthSimulator(rc.scenario, indices, steps=rc.implementation.truth)
    xs, ts = [], []
    for chunk in nominal.chunks():
        x, _ = truth.step_chunk(chunk)
        k = chunk.k0 + 1 + np.arange(len(chunk.t_s))
        keep = torch.as_tensor(np.nonzero(k % every == 0)[0])
        xs.append(x[:, keep])
        ts.append(chunk.t_s[keep])
    return torch.cat(ts).numpy(), torch.cat(xs, 1).numpy()


def horizontal_position_error_m(x, lat_deg, system=0):
    r_m, r_n = (float(v) for v in earth.radii(torch.tensor(math.radians(lat_deg), dtype=torch.float64)))
    o = 15 * system
    return np.hypot(x[..., o + 6] * r_m, x[..., o + 7] * r_n * math.cos(math.radians(lat_deg)))


def test_schuler_oscillation_from_an_accelerometer_bias():
    bias_ug = 100.0
    rc = run_config("rotation=none", "faults=single", "faults.sensor=acc1_y",
                    f"faults.magnitude={bias_ug}", "faults.onset_s=0", "duration_h=6",
                    "sim.chunk_s=3600", *DETERMINISTIC)
    t, x = truth_series(rc, every=10)
    dlat = x[0, :, 6] - x[0, :, 6].mean()
    # period from the upward zero crossings of the latitude error
    up = np.nonzero((dlat[:-1] < 0) & (dlat[1:] >= 0))[0]
    tc = t[up] - dlat[up] * (t[up + 1] - t[up]) / (dlat[up + 1] - dlat[up])
    period = np.diff(tc).mean()
    assert len(up) >= 3
    expected_period = earth.schuler_period_s(math.radians(28.222))
    assert abs(period - expected_period) / expected_period < 0.01
    # tilt about east oscillates about -∇/g with amplitude ∇/g (heading 0: body y = north)
    g = float(earth.gravity(torch.tensor(math.radians(28.222), dtype=torch.float64)))
    tilt = x[0, :, 0]
    expected = bias_ug * UG / g
    assert abs((tilt.max() - tilt.min()) / 2 - expected) / expected < 0.03
    assert abs(tilt.mean() + expected) / expected < 0.05


@pytest.fixture(scope="module")
def drift_runs():
    common = ["faults=single", "faults.sensor=gyro1_y", "faults.magnitude=0.01", "faults.onset_s=0",
              "duration_h=24", "sim.chunk_s=3600", *DETERMINISTIC]
    out = {}
    for rot in ("sixteen", "none"):
        rc = run_config(f"rotation={rot}", *common)
        t, x = truth_series(rc, every=600)
        out[rot] = (t, horizontal_position_error_m(x[0], 28.222))
    return out


def test_rotation_cuts_the_position_error_of_a_gyro_drift_tenfold(drift_runs):
    t, rotating = drift_runs["sixteen"]
    _, fixed = drift_runs["none"]
    assert t[-1] == 24 * 3600
    assert fixed[-1] > 10 * rotating[-1]
    assert fixed[-1] > 1000.0  # a 0.01 deg/h north gyro drift: kilometres in a day


@pytest.mark.slow
def test_halving_the_internal_step_changes_the_24h_position_error_by_under_1_percent():
    common = ["faults=single", "faults.sensor=acc1_x", "faults.magnitude=50", "faults.onset_s=0",
              "duration_h=24", "imu.noise=false", "imu.acc_residual_bias_ug=0",
              "imu.gyro_residual_bias_dph=0.01", "initial.level_arcsec=2", "initial.heading_arcsec=30"]
    errors = []
    for dt, every in ((1.0, 3600), (0.5, 7200)):
        rc = run_config(*common, f"sim.dt_s={dt}", f"store.every_s={dt}", "sim.chunk_s=3600")
        _, x = truth_series(rc, every=every)
        errors.append(horizontal_position_error_m(x[0, -1], 28.222))
    assert errors[0] > 10.0
    assert abs(errors[0] - errors[1]) / errors[0] < 0.01


def test_step_fault_appears_in_the_truth_exactly_at_onset():
    rc = run_config("faults=single", "faults.sensor=acc2_z", "faults.magnitude=1500",
                    "faults.onset_s=600", "duration_h=0.25", "imu.noise=false")
    t, x = truth_series(rc, every=1)
    k = int(np.nonzero(t == 600.0)[0][0])
    jump = x[0, :, 29] - x[0, 0, 29]
    assert np.all(jump[:k] == 0.0)
    assert abs(jump[k] - 1500 * UG) < 1e-15
    assert np.allclose(jump[k:], 1500 * UG, rtol=0, atol=1e-15)


def test_ramp_fault_reaches_its_magnitude_after_ramp_s():
    rc = run_config("faults=single", "faults.sensor=gyro1_z", "faults.magnitude=0.3",
                    "faults.onset_s=100", "faults.kind=ramp", "faults.ramp_s=200",
                    "duration_h=0.2", "imu.noise=false")
    t, x = truth_series(rc, every=1)
    b = (x[0, :, 11] - x[0, 0, 11]) / DPH
    assert abs(b[t == 200.0][0] - 0.15) < 1e-12 and abs(b[t == 400.0][0] - 0.3) < 1e-12
    assert abs(b[t == 700.0][0] - 0.3) < 1e-12 and b[t == 100.0][0] == 0.0


def test_trajectory_is_bit_identical_alone_in_a_batch_or_another_shard():
    rc = run_config("faults=paper_mc", "faults.onset_window_h=[0.1,0.2]", "duration_h=0.3",
                    "faults.fault_fraction=0.5")
    nominal = NominalModel(rc.scenario)
    # trajectory 21: lane 0 of a lone tile, lane 5 of the second tile of a batch of 40 (whose
    # last tile is padded), lane 8 of the first tile of another shard
    alone = TruthSimulator(rc.scenario, [21], steps=rc.implementation.truth)
    batch = TruthSimulator(rc.scenario, range(40), steps=rc.implementation.truth)
    other_shard = TruthSimulator(rc.scenario, range(13, 30), steps=rc.implementation.truth)
    for chunk in nominal.chunks():
        xa, za = alone.step_chunk(chunk)
        xb, zb = batch.step_chunk(chunk)
        xc, zc = other_shard.step_chunk(chunk)
        assert torch.equal(xa[0], xb[21]) and torch.equal(za[0], zb[21])
        assert torch.equal(xa[0], xc[8]) and torch.equal(za[0], zc[8])
    assert not torch.equal(xb[0], xb[1])
    assert (batch.labels.sensor[:40] >= 0).any() and (batch.labels.sensor[:40] < 0).any()


def test_chunk_length_does_not_change_the_data():
    rc1 = run_config("faults=none", "duration_h=0.5", "sim.chunk_s=300")
    rc2 = run_config("faults=none", "duration_h=0.5", "sim.chunk_s=450")
    _, x1 = truth_series(rc1, indices=range(3), every=1)
    _, x2 = truth_series(rc2, indices=range(3), every=1)
    assert np.array_equal(x1, x2)


def test_cruise_motion_moves_the_ship_and_sways_it():
    rc = run_config("trajectory=cruise", "faults=none", "duration_h=1")
    nav = rc.scenario.motion.sample(torch.tensor([0.0, 3600.0], dtype=torch.float64))
    r_m, _ = earth.radii(torch.tensor(math.radians(28.222), dtype=torch.float64))
    north = float(nav["lat"][1] - nav["lat"][0]) * float(r_m)
    assert abs(north - 8.0 * math.cos(math.radians(45)) * 3600) < 1.0
    # specific force is gravity up plus a small Coriolis term; C_b^n stays orthonormal
    assert abs(float(nav["f"][0, 2]) - 9.79) < 0.01
    c = nav["c_bn"]
    assert torch.allclose(c @ c.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand(2, 3, 3), atol=1e-12)


def test_compiled_truth_kernel_reproduces_the_torch_recursion():
    """The CPU kernel against the eager PyTorch loop, with a fault, both systems, 3 chunks."""
    rc = run_config("duration_h=0.25", "faults=single", "faults.onset_s=400",
                    "faults.sensor=gyro2_z", "faults.magnitude=0.1", "sim.chunk_s=300")
    nominal = NominalModel(rc.scenario)
    fast = TruthSimulator(rc.scenario, range(5), steps=stages("compiled").truth)
    ref = TruthSimulator(rc.scenario, range(5), steps=stages("torch").truth)
    for chunk in nominal.chunks():
        (xa, za), (xb, zb) = fast.step_chunk(chunk), ref.step_chunk(chunk)
        scale = xb.abs().amax((0, 1)) + 1e-30
        assert float(((xa - xb).abs() / scale).max()) < 1e-10
        assert torch.allclose(za, zb, rtol=1e-9, atol=1e-9 * float(zb.abs().max()))
    assert float(xa[:, -1, 15 + 9 + 2].max()) > 0.09 * DPH  # the fault reached the truth
