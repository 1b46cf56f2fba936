"""The strapdown mechanisation's eager reference: against the compiled kernel, across
chunks, and against the physics of a stationary IMU."""

import math

import pytest
import torch
from conftest import run_config, stages

from drinsgen.model import earth
from drinsgen.model.attitude import attitude_error, skew
from drinsgen.model.scenario import system_mounting
from drinsgen.model.units import DPH, UG
from drinsgen.truth.imu_samples import gauge_heights, increments
from drinsgen.truth.mechanisation import (StrapdownSystem, dcm_to_quaternion, mechanise_reference,
                                          quaternion_to_dcm)
from drinsgen.truth.strapdown import truth_navigation

DT = 0.01  # 100 Hz
DURATION_S = 60.0
B = 3


@pytest.fixture(scope="module")
def cruise():
    """60 s of 100 Hz increments of system 1 along the cruise (8 m/s, sway), through the
    first gimbal flip (10 °/s for 18 s) of the 16-position scheme; per-output-step biases
    and per-sample noise for B = 3 solutions, started with small alignment errors."""
    sc = run_config("duration_h=1", "trajectory=cruise", "faults=none").scenario
    per = int(round(sc.dt_s / DT))
    n_out = int(round(DURATION_S / sc.dt_s))
    dth, dv = increments(sc.motion, sc.rotation, sc.offsets_s[0], system_mounting(sc, 0), 0.0,
                         n_out * per, DT, None)
    gauge = gauge_heights(sc.motion, None, 0.0, n_out * per // 2, 2 * DT)
    g = torch.Generator().manual_seed(7)
    f64 = dict(dtype=torch.float64)
    scale = torch.tensor([0.01 * DPH] * 3 + [50 * UG] * 3, **f64)
    bias = scale * (1.0 + 0.1 * torch.randn(B, n_out, 6, generator=g, **f64))
    noise = torch.tensor([1e-7] * 3 + [1e-5] * 3, **f64) * torch.randn(B, n_out * per, 6,
                                                                       generator=g, **f64)
    c0, v0, p0 = truth_navigation(sc, 0, torch.zeros(1, **f64))
    e0 = torch.randn(B, 9, generator=g, **f64) * torch.tensor(
        [1e-5] * 3 + [1e-3] * 3 + [1e-9, 1e-9, 0.1], **f64)
    start = (torch.linalg.matrix_exp(skew(-e0[:, :3])) @ c0, v0 + e0[:, 3:6], p0 + e0[:, 6:9])
    return dict(sc=sc, per=per, dth=dth, dv=dv, gauge=gauge, bias=bias, noise=noise,
                start=start)


def _system(d, backend):
    sd = StrapdownSystem(B, DT, d["sc"].vertical_damping_period_s, stages(backend).truth.mechanise)
    sd.start(*d["start"])
    return sd


def _run(sd, d, k0=0, k1=None):
    """Output steps k0 … k1 − 1 of the fixture's run."""
    k1 = d["bias"].shape[1] if k1 is None else k1
    per = d["per"]
    s = slice(k0 * per, k1 * per)
    return sd.run(d["dth"][s], d["dv"][s], d["bias"][:, k0:k1], per,
                  d["gauge"][k0 * per // 2:k1 * per // 2], d["noise"][:, s])


@pytest.fixture(scope="module")
def reference(cruise):
    """The reference's 60 s run in one call: (outputs, the system with its final state)."""
    sd = _system(cruise, "torch")
    return _run(sd, cruise), sd


def test_reference_reproduces_the_kernel(cruise, reference):
    """The eager reference and the Numba kernel, same inputs, 60 s at 100 Hz: every output
    step and the final state agree to rounding.  Measured on the development machine:
    attitude 0 rad (the same bits), velocity 6e-17 m/s, L and λ 0 rad, h 5e-16 m.  The
    bounds leave room for another platform's libm and BLAS: a 1-ulp change of the initial
    attitude moves the velocity by 1.4e-13 m/s over this run."""
    k = _system(cruise, "compiled")
    (ck, vk, pk), ((cr, vr, pr), r) = _run(k, cruise), reference
    assert ck.shape == cr.shape == (B, 60, 3, 3)
    assert float(attitude_error(cr, ck).abs().max()) < 1e-13
    assert float((vr - vk).abs().max()) < 1e-11
    assert float((pr - pk)[..., :2].abs().max()) < 1e-14
    assert float((pr - pk)[..., 2].abs().max()) < 1e-10
    assert float((r.quat - k.quat).abs().max()) < 1e-13
    assert torch.equal(r.vel, vr[:, -1]) and torch.equal(r.pos, pr[:, -1])
    assert float((r.vel - k.vel).abs().max()) < 1e-11
    assert float((r.pos - k.pos)[:, :2].abs().max()) < 1e-14
    # the run is not trivial: the sensor errors show in the solutions
    _, vt, _ = truth_navigation(cruise["sc"], 0, torch.arange(1, 61, dtype=torch.float64))
    assert float((vk - vt).abs().max()) > 1e-3


def test_reference_continues_across_chunks(cruise, reference):
    """Two calls of 30 s give the same bits as one of 60 s: the state (quat, vel, pos)
    carries the whole recursion."""
    one = reference[0]
    sd = _system(cruise, "torch")
    first, second = _run(sd, cruise, 0, 30), _run(sd, cruise, 30, 60)
    for a, b1, b2 in zip(one, first, second):
        assert torch.equal(a, torch.cat([b1, b2], 1))


def test_stationary_imu_stays_put_and_a_bias_starts_the_schuler_loop():
    """Physics, independent of both codes: an IMU at rest on the Earth at 28° N, its axes
    turned by a fixed C_s^n, senses exactly Δθ = C_n^s ω_ie^n dt and Δv = C_n^s [0, 0, g] dt.
    With these ideal increments the reference stays at rest over 60 s: |v| < 1e-9 m/s
    (measured 9e-11), attitude within 1e-12 rad (1.6e-13, rounding), L, λ within 1e-13 rad
    (0) and h within 1e-8 m (2e-9: the first-order frame-rotation correction (I − ½ζ×)
    leaves −(1/12) ω_ie × (ω_ie × f) T² ≈ 1.3e-12 m/s² upward, the measured rate).  With an
    accelerometer bias ∇ along the east axis, the east velocity error is the start of the
    Schuler oscillation, δv_E = ∇ sin(ω_s t)/ω_s, to 1e-4 (measured 1e-5), finer than its
    departure from ∇ t (9e-4 at 60 s)."""
    f64 = dict(dtype=torch.float64)
    lat, n_out, per = math.radians(28.222), 60, 100
    n = n_out * per
    c_sn = torch.linalg.matrix_exp(skew(torch.tensor([0.3, -0.2, 1.0], **f64)))
    lat_t, h0 = torch.tensor(lat, **f64), 0.0
    w_n = torch.tensor([0.0, earth.OMEGA_IE * math.cos(lat), earth.OMEGA_IE * math.sin(lat)], **f64)
    f_n = torch.tensor([0.0, 0.0, float(earth.gravity(lat_t, h0))], **f64)
    dth = (c_sn.T @ w_n * DT).expand(n, 3)
    dv = (c_sn.T @ f_n * DT).expand(n, 3)
    nabla = 100 * UG
    bias = torch.zeros(2, n_out, 6, **f64)
    bias[1, :, 3:] = c_sn.T @ torch.tensor([nabla, 0.0, 0.0], **f64)  # east in the nav frame
    k1, wv2 = 1e-2, 1e-5
    quat = dcm_to_quaternion(c_sn).expand(2, 4).clone()
    vel = torch.zeros(2, 3, **f64)
    pos = torch.tensor([[lat, 0.5, h0]] * 2, **f64)
    start = pos.clone()  # the call advances pos in place
    q, v, p = mechanise_reference(dth, dv, bias, None, per, DT, torch.full((n // 2,), h0, **f64),
                                  k1, wv2 + earth.FREE_AIR_GRADIENT, quat, vel, pos)
    c = quaternion_to_dcm(q)
    # at rest
    assert float(v[0].abs().max()) < 1e-9
    assert float(attitude_error(c[0], c_sn).abs().max()) < 1e-12
    assert float((p[0, :, :2] - start[0, :2]).abs().max()) < 1e-13
    assert float((p[0, :, 2] - h0).abs().max()) < 1e-8
    # biased: the Schuler loop's first minute
    t = torch.arange(1, n_out + 1, **f64)
    w_s = 2 * math.pi / earth.schuler_period_s(lat)
    expected = nabla * torch.sin(w_s * t) / w_s
    assert float(((v[1, :, 0] - expected) / expected).abs().max()) < 1e-4
    assert float((nabla * t[-1] - expected[-1]) / expected[-1]) > 5e-4  # the loop shows
