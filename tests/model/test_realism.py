"""The unmodelled error sources' formulas, each against an independent construction."""

import math

import numpy as np
import pytest
import torch

from drinsgen.model import realism as rl
from drinsgen.model.attitude import attitude_error, axis_rotation, skew


def test_misalignment_matrix_is_the_rotation_of_the_input_for_a_rotated_triad():
    # a triad turned by the small rotation δ senses Rᵀu: its error is (Rᵀ − I)u = −δ×u, i.e.
    # N = −[δ×], whose off-diagonal entries (01, 02, 10, 12, 20, 21) are (δz, −δy, −δz, δx, δy, −δx)
    d = torch.tensor([3.0, -2.0, 5.0], dtype=torch.float64) * 4.8e-6
    r = torch.linalg.matrix_exp(skew(d))
    n = rl.misalignment_matrix(torch.stack([d[2], -d[1], -d[2], d[0], d[1], -d[0]]))
    u = torch.tensor([0.17, -0.05, 9.8], dtype=torch.float64)
    assert torch.allclose(n @ u, r.T @ u - u, rtol=0, atol=1e-9 * float(u.norm()))
    # and a non-orthogonal triad (axis x leaning towards y only) senses u_x + ε u_y on x
    n = rl.misalignment_matrix(torch.tensor([1e-5, 0, 0, 0, 0, 0], dtype=torch.float64))
    assert torch.allclose(n @ u, torch.tensor([1e-5 * -0.05, 0, 0], dtype=torch.float64))


def test_scale_factor_error_is_k_plus_or_minus_a_times_the_input():
    k, a = torch.full((3,), 5e-6, dtype=torch.float64), torch.full((3,), 1e-6, dtype=torch.float64)
    u = torch.tensor([0.1745, -0.1745, 0.0], dtype=torch.float64)
    e = rl.scale_factor_error(u, k, a)
    assert e.tolist() == pytest.approx([6e-6 * 0.1745, -4e-6 * 0.1745, 0.0])


def test_gimbal_error_matches_the_rotation_matrices():
    # encoder readings off by e_α, e_β and axes off orthogonal by ν: the first-order angle
    # g with Ĉ_s^b = (I + g×) C_s^b, against the matrices themselves
    alpha, beta = torch.tensor(2.1, dtype=torch.float64), torch.tensor(-0.7, dtype=torch.float64)
    e_a, e_b = torch.tensor(9.7e-6, dtype=torch.float64), torch.tensor(-4.1e-6, dtype=torch.float64)
    nu = torch.tensor([0.0, 1.4e-5, -0.6e-5], dtype=torch.float64)
    true = axis_rotation(0, alpha) @ torch.linalg.matrix_exp(skew(nu)) @ axis_rotation(2, beta)
    read = axis_rotation(0, alpha + e_a) @ axis_rotation(2, beta + e_b)
    g = rl.gimbal_attitude_error(alpha, beta, e_a, e_b, nu, 0, 2)
    # (I + g×) = read trueᵀ, i.e. φ = −g in the convention read = (I − φ×) true
    assert torch.allclose(g, -attitude_error(read, true), rtol=1e-4, atol=1e-10)


def test_quantisation_error_is_within_half_a_step():
    q = 0.62 * 4.848e-6
    a = torch.linspace(-3, 3, 10001, dtype=torch.float64)
    err = rl.quantise(a, q) - a
    assert float(err.abs().max()) <= 0.5 * q * (1 + 1e-9) and float(err.abs().max()) > 0.45 * q


def test_flexure_ar2_has_the_oscillators_variance_and_autocorrelation():
    sigma, period, zeta, dt = 2.0, 8.0, 0.1, 1.0
    a1, a2, c = rl.flexure_ar2(sigma, period, zeta, dt)
    # the AR(2)'s autocorrelation from its Yule-Walker recursion, against the continuous
    # damped oscillator's at the sample lags
    rho = [1.0, a1 / (1.0 - a2)]
    for _ in range(2, 16):
        rho.append(a1 * rho[-1] + a2 * rho[-2])
    assert np.allclose(rho, rl.flexure_autocorrelation(np.arange(16) * dt, period, zeta), atol=0.03)
    # the stationary variance of a long simulated run
    rng = np.random.default_rng(1)
    from scipy.signal import lfilter
    y = lfilter([c], [1.0, -a1, -a2], rng.standard_normal(400_000))[2000:]
    assert np.std(y) == pytest.approx(sigma, rel=0.02)


def test_flicker_components_have_a_flat_allan_floor():
    s = rl.flicker_components(1.0)
    taus = np.asarray(rl.FLICKER_TAUS_S)
    T = np.geomspace(*rl.FLICKER_BAND_S, 30)
    adev = np.sqrt(sum(rl.allan_variance_gauss_markov(si, t, T) for si, t in zip(s, taus)))
    assert np.all(np.abs(adev - 1.0) < 0.1)
    # the Gauss-Markov Allan variance's limits: rate random walk 2σ²T/(3τ) for T ≪ τ and
    # white 2σ²τ/T for T ≫ τ (IEEE Std 952 slopes +1/2 and −1/2 in deviation)
    assert rl.allan_variance_gauss_markov(1.0, 1e4, 1.0) == pytest.approx(2.0 / 3e4, rel=1e-3)
    assert rl.allan_variance_gauss_markov(1.0, 1.0, 1e5) == pytest.approx(2e-5, rel=1e-4)


def test_validate_names_the_field():
    # an unknown source is the schema's to refuse (tests/test_config.py)
    with pytest.raises(ValueError, match="realism.flexure_damping"):
        rl.ErrorSources(flexure_damping=1.0).validate()
    with pytest.raises(ValueError, match="realism.gyro_flicker_dph: -1; allowed: >= 0"):
        rl.ErrorSources(gyro_flicker_dph=-1).validate()
    assert math.isfinite(rl.ErrorSources().flexure_period_s)
