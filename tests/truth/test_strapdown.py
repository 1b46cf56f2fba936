"""The strapdown mechanisation against analytic truths and against the error-state model."""

import math

import numpy as np
import pytest
import torch
from conftest import run_config
from strapdown_helpers import (error_state_navigation_errors, horizontal_position_m,
                               strapdown_navigation_errors)

from drinsgen.model import earth
from drinsgen.model.attitude import attitude_error
from drinsgen.model.units import ARCSEC, DPH, UG
from drinsgen.truth.mechanisation import dcm_to_quaternion, quaternion_to_dcm


def error_free_solution(rc, system, imu_rate_hz, velocity_mps):
    """System ``system``'s strapdown errors (1, T, 9) with error-free sensors, checked to stay
    within 0.05″ in attitude, ``velocity_mps`` in velocity and 5 cm horizontally."""
    e = strapdown_navigation_errors(rc.scenario, system, torch.zeros(1, 6, dtype=torch.float64),
                                    imu_rate_hz=imu_rate_hz)
    lat = math.radians(rc.scenario.motion.latitude_deg)
    assert float(e[..., :3].abs().max()) < 0.05 * ARCSEC
    assert float(e[..., 3:6].abs().max()) < velocity_mps
    assert float(horizontal_position_m(e, lat).max()) < 0.05
    return e

def test_quaternion_round_trip():
    g = torch.Generator().manual_seed(0)
    a = torch.linalg.qr(torch.randn(64, 3, 3, generator=g, dtype=torch.float64))[0]
    a = a * torch.det(a).sign().view(-1, 1, 1)  # proper rotations
    assert torch.allclose(quaternion_to_dcm(dcm_to_quaternion(a)), a, atol=1e-14)


def test_attitude_error_reads_a_known_small_rotation():
    phi = torch.tensor([2e-5, -3e-5, 5e-5], dtype=torch.float64)
    from drinsgen.model.attitude import skew
    c = torch.linalg.matrix_exp(skew(torch.tensor([0.3, -1.0, 2.0], dtype=torch.float64)))
    assert torch.allclose(attitude_error(torch.linalg.matrix_exp(skew(-phi)) @ c, c), phi,
                          rtol=1e-8, atol=1e-15)


@pytest.mark.parametrize("trajectory", ["moored", "cruise"])
def test_error_free_sensors_navigate_the_true_motion(trajectory):
    """Ideal increments through the mechanisation reproduce the truth (16-position rotation
    at 10 °/s, and for the cruise 10 m/s with roll/pitch/yaw sway): over 2 h the solution
    stays within 0.05″, 10⁻⁵ m/s and 5 cm of it, so the algorithm errors are negligible
    against those any IMU error produces."""
    rc = run_config("duration_h=2", f"trajectory={trajectory}", "faults=none")
    e = error_free_solution(rc, 0, 100.0, velocity_mps=1e-5)
    assert float(e[..., 8].abs().max()) < 0.01


def test_stationary_accelerometer_bias_gives_the_schuler_oscillation():
    """No rotation, moored, a 100 µg accelerometer bias along the IMU x axis (east): the
    east velocity error oscillates with the Schuler period, and the north tilt about its
    equilibrium ∇/g, where the tilted gravity cancels the bias (analytic results,
    independent of the error model)."""
    rc = run_config("duration_h=3", "trajectory=moored", "rotation=none", "faults=none")
    bias = torch.tensor([[0.0, 0.0, 0.0, 100 * UG, 0.0, 0.0]], dtype=torch.float64)
    e = strapdown_navigation_errors(rc.scenario, 0, bias, imu_rate_hz=50.0)[0]
    t = np.arange(1, e.shape[0] + 1) * rc.scenario.dt_s
    schuler = earth.schuler_period_s(math.radians(rc.scenario.motion.latitude_deg))
    dv_e = e[:, 3].numpy()
    crossings = t[1:][np.diff(np.sign(dv_e - dv_e.mean())) != 0]
    assert abs(2 * np.mean(np.diff(crossings)) / schuler - 1) < 0.01
    g = float(earth.gravity(torch.tensor(math.radians(28.222), dtype=torch.float64)))
    two_periods = t <= 2 * schuler
    tilt = float(e[two_periods, 1].mean())
    assert abs(tilt / (100 * UG / g) - 1) < 0.02


@pytest.mark.slow
@pytest.mark.parametrize("trajectory", ["moored", "cruise"])
def test_error_model_reproduces_the_strapdown_errors_over_24h(trajectory):
    """The cross-check of the error-state simulation: the same gyro drifts and accelerometer
    biases, through the nonlinear strapdown solution and through the linear error model
    (16-position rotation, 24 h).  Horizontal position error within 5 % of its maximum,
    attitude within 2″, velocity within 5 % of its maximum."""
    rc = run_config("duration_h=24", f"trajectory={trajectory}", "faults=none", "sim.chunk_s=3600")
    bias = torch.tensor([[0.01 * DPH, -0.01 * DPH, 0.02 * DPH, 50 * UG, -40 * UG, 30 * UG],
                         [-0.02 * DPH, 0.005 * DPH, -0.01 * DPH, -80 * UG, 60 * UG, -50 * UG]],
                        dtype=torch.float64)
    init = torch.tensor([[5 * ARCSEC, -5 * ARCSEC, 60 * ARCSEC, 0.001, -0.001, 0, 0, 0, 0]] * 2,
                        dtype=torch.float64)
    sd = strapdown_navigation_errors(rc.scenario, 1, bias, init, imu_rate_hz=50.0)
    es = error_state_navigation_errors(rc.scenario, 1, bias, init)
    lat = math.radians(rc.scenario.motion.latitude_deg)
    pos_sd, pos_es = (horizontal_position_m(e, lat) for e in (sd, es))
    diff = horizontal_position_m(sd - es, lat)
    assert float(diff.max()) < 0.05 * float(pos_sd.max())
    assert float((sd[..., :3] - es[..., :3]).abs().max()) < 2 * ARCSEC
    dv = (sd[..., 3:5] - es[..., 3:5]).abs().max()
    assert float(dv) < 0.05 * float(sd[..., 3:5].abs().max())
    assert float(pos_sd.max()) > 50.0  # the errors are large enough to make this a test


@pytest.mark.slow
def test_diagnosis_agrees_between_fidelities(tmp_path):
    """The same 16 runs (12 with one fault of the paper's design, every sensor once), through
    the error-state simulation and through two strapdown solutions at 100 Hz: the same
    alarms, the same isolated sensors, detection delays that agree to a few per cent (a
    slowly rising diagnosis function, whose threshold crossing a small difference in the
    estimates moves, may differ by up to a third of its delay: 26 % and 20 % were the worst
    of three seeds), and nearly the same learnt residual normalisation."""
    import h5py

    from drinsgen.pipeline import run_shard
    runs = {}
    for fidelity in ("error_state", "strapdown"):
        rc = run_config("n_trajectories=16", "batch_size=16", f"fidelity={fidelity}",
                        "store.truth=true", output_dir=str(tmp_path / fidelity))
        with h5py.File(run_shard(rc).path) as f:
            assert f.attrs["fidelity"] == fidelity
            runs[fidelity] = {k: f[k][...] for k in ("verdicts/alarm", "verdicts/sensor",
                                                     "verdicts/time_s", "labels/fault_sensor",
                                                     "labels/fault_time_s",
                                                     "filter/normalisation", "truth/x")}
    a, b = runs["error_state"], runs["strapdown"]
    assert (a["labels/fault_sensor"] >= 0).sum() == 12
    assert np.array_equal(a["verdicts/alarm"], b["verdicts/alarm"])
    assert np.array_equal(a["verdicts/sensor"], b["verdicts/sensor"])
    assert np.array_equal(b["verdicts/sensor"], b["labels/fault_sensor"])
    delay = a["verdicts/time_s"] - a["labels/fault_time_s"]
    relative = np.abs(a["verdicts/time_s"] - b["verdicts/time_s"])[delay > 0] / delay[delay > 0]
    assert len(relative) >= 10 and np.median(relative) < 0.05 and relative.max() < 0.33
    assert np.allclose(a["filter/normalisation"], b["filter/normalisation"], rtol=0.02)
    # the stored truth of the strapdown run is its navigation error, of the same size
    att = lambda x: np.abs(x[..., :3]).max()  # noqa: E731
    assert 0.5 < att(b["truth/x"]) / att(a["truth/x"]) < 2.0


LEVER = "observation.lever_arm_m=[5.0,20.0,-3.0]"


def test_an_imu_away_from_the_sway_centre_navigates_its_own_point():
    """System 2 at a 21 m lever arm on a swaying, cruising ship (lever-arm accelerations of
    ~0.2 m/s²): with error-free sensors its solution follows its own point's truth as
    closely as the reference IMU follows the reference point."""
    rc = run_config("duration_h=0.5", "trajectory=cruise", "faults=none", LEVER)
    error_free_solution(rc, 1, 50.0, velocity_mps=2e-5)


def test_the_lever_arm_compensated_observation_matches_the_collocated_one():
    """The navigation computer brings system 2's solution to system 1's point with its own
    attitude, gyro rates and the calibrated lever arm: the observations then differ from
    those of collocated systems (same sensors, same draws) by less than a tenth of their
    noise (the rest: the same sensor errors act on a slightly different motion)."""
    from drinsgen.model.nominal import NominalModel
    from drinsgen.truth.strapdown import StrapdownTruthSimulator
    base = ("duration_h=0.25", "trajectory=cruise", "faults=none", "fidelity=strapdown")
    near, far = run_config(*base), run_config(*base, LEVER)
    a = StrapdownTruthSimulator(near.scenario, range(3), steps=near.implementation.truth)
    b = StrapdownTruthSimulator(far.scenario, range(3), steps=far.implementation.truth)
    sigma = NominalModel(near.scenario).obs_sigma_si
    worst = torch.zeros(9, dtype=torch.float64)
    for chunk in NominalModel(near.scenario).chunks():
        (_, za), (_, zb) = a.step_chunk(chunk), b.step_chunk(chunk)
        worst = torch.maximum(worst, ((za - zb).abs() / sigma).amax((0, 1)))
    assert float(worst.max()) < 0.1, worst
    assert float(worst[:3].max()) < 0.01  # attitude: the frames were turned, 0.6″ for 20 m
