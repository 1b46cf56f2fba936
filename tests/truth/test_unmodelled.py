"""The truth's unmodelled errors and fault kinds, each against an independent result."""

import math

import numpy as np
import pytest
import torch
from conftest import run_config, stages
from test_error_state import DETERMINISTIC

from drinsgen.model.attitude import attitude_error, axis_rotation, skew
from drinsgen.model.faults import KINDS, draw_labels
from drinsgen.model.nominal import NominalModel
from drinsgen.model.realism import FLICKER_STEP_S, flexure_autocorrelation
from drinsgen.model.units import ARCSEC, DPH, UG
from drinsgen.truth import make_truth
from drinsgen.truth.unmodelled import UnmodelledErrors

FLIP_RATE = math.radians(10.0)


def errors(*overrides, n=4):
    rc = run_config("realism=marine", *overrides)
    sc = rc.scenario
    return sc, UnmodelledErrors(sc, range(n), draw_labels(sc.faults, sc.seed, range(n), sc.dt_s),
                                steps=stages().truth)


def steps(t0, n):
    return torch.arange(t0, t0 + n, dtype=torch.float64)


# ---------------------------------------------------------------- scale factor
def test_scale_factor_is_an_apparent_drift_of_sf_times_rate_on_a_flip():
    # the 16-position table starts with Z+: system 1's inner axis turns at +10 °/s for 18 s
    sc, u = errors("realism.sources=[scale_factor]", "faults=none")
    e = u.sensor_errors(steps(0, 18))[:, 2:16, 2]  # gyro1_z during the flip (whole steps)
    expected = (u.sf_k[:, 2] + u.sf_a[:, 2]) * FLIP_RATE
    # the Earth rate's share on z (≤ 15 °/h × 6 ppm) is below 1e-4 °/h
    assert np.allclose(e, expected[:, None], rtol=0, atol=1e-4 * DPH)
    assert np.abs(expected).max() / DPH > 0.05  # 5 ppm at 10 °/s: 0.18 °/h


def _cycle_attitude(sc, u, nominal):
    """System 1's attitude error from its gyros' sensor errors over the first cycle,
    φ(t) = −∫ C_s^n δω dt (the Earth-rate coupling, ≈ 1e-4 of it here, left out): its end
    value and its mean over the cycle (rad, (B, 3) each)."""
    n = int(sc.rotation.cycle_s)
    e = torch.from_numpy(u.sensor_errors(steps(0, n))[:, :, 0:3])
    c = nominal.imu_to_nav(steps(0, n) + 0.5, 0)
    phi = -np.cumsum(torch.einsum("kij,bkj->bki", c, e).numpy(), 1) * sc.dt_s
    return phi[:, -1], phi.mean(1)


def _table_prediction(sc, nominal, gain):
    """The same from the rotation table alone: flip j about IMU axis i, by the signed angle
    θ_j (fixed nav-frame axis n_j during it), adds −gain(i, θ_j)·n_j to φ, linearly over its
    duration d_j; over a cycle of length T it counts in the mean for (T − t_j − d_j/2)/T."""
    rot, t = sc.rotation, 0.0
    end, mean = 0.0, 0.0
    cycle = rot.cycle_s
    for axis, angle in rot.flips:
        d = abs(angle) / rot.rate_radps
        mid = torch.tensor([t + 0.5 * d], dtype=torch.float64)
        if axis == rot.inner_axis:  # turns about the IMU's own inner axis
            i, sign = axis, 1.0
        else:  # about the base's outer axis: ± the IMU axis along it now
            body_axis = torch.zeros(3, dtype=torch.float64)
            body_axis[axis] = 1.0
            in_imu = rot.imu_to_body(mid)[0].T @ body_axis
            i = int(torch.argmax(in_imu.abs()))
            sign = float(torch.sign(in_imu[i]))
        e = torch.zeros(3, dtype=torch.float64)
        e[i] = 1.0
        n_j = (nominal.imu_to_nav(mid, 0)[0] @ e).numpy()
        step = -gain(i, angle * sign)[:, None] * n_j
        end = end + step
        mean = mean + step * (cycle - t - 0.5 * d) / cycle
        t += d + rot.stop_s
    return end, mean


def test_scale_factor_over_a_cycle_matches_the_table():
    # the 16-position table cancels both a symmetric (k·θ) and an asymmetric (a·|θ|) error
    # in the attitude after a whole cycle; the symmetric one leaves a mean tilt over the
    # cycle (about the outer axis), the asymmetric one none: what drives the position error
    sym_sc, sym = errors("realism.sources=[scale_factor]", "realism.gyro_scale_asymmetry_ppm=0",
                         "faults=none", "trajectory=moored")
    asym_sc, asym = errors("realism.sources=[scale_factor]", "realism.gyro_scale_factor_ppm=0",
                           "faults=none", "trajectory=moored")
    nominal = NominalModel(sym_sc)
    for u, sc, gain in ((sym, sym_sc, lambda i, th: sym.sf_k[:, i] * th),
                        (asym, asym_sc, lambda i, th: asym.sf_a[:, i] * abs(th))):
        scale = max(np.abs(gain(i, math.pi)).max() for i in range(3))  # the largest flip's error
        end, mean = _table_prediction(sc, nominal, gain)
        got_end, got_mean = _cycle_attitude(sc, u, nominal)
        assert np.abs(end).max() < 1e-9 * scale  # the table's cancellation
        # what the table leaves out: the Earth rate's share, ≤ k·ω_ie·T = 0.03 kπ
        assert np.abs(got_end).max() < 0.04 * scale
        assert np.allclose(got_mean, mean, rtol=0, atol=0.02 * scale)
    assert np.abs(_table_prediction(sym_sc, nominal, lambda i, th: sym.sf_k[:, i] * th)[1]).max() \
        > 0.1 * np.abs(sym.sf_k[:, :3]).max() * math.pi
    assert np.abs(_table_prediction(asym_sc, nominal, lambda i, th: asym.sf_a[:, i] * abs(th))[1]).max() \
        < 1e-6 * np.abs(asym.sf_a[:, :3]).max() * math.pi


def test_symmetric_scale_factor_drives_the_position_error_and_asymmetric_does_not():
    def position_error(*overrides):
        rc = run_config("realism=marine", "realism.sources=[scale_factor]",
                        "realism.acc_scale_factor_ppm=0", "realism.acc_scale_asymmetry_ppm=0",
                        "faults=none", "duration_h=2.08", *DETERMINISTIC, *overrides)
        truth, nominal = make_truth(rc.scenario, [0, 1], steps=rc.implementation.truth), NominalModel(rc.scenario)
        for chunk in nominal.chunks():
            x, _ = truth.step_chunk(chunk)
        return np.abs(x[:, -1, 6:8].numpy()).max() * 6.37e6  # system 1, m
    sym = position_error("realism.gyro_scale_asymmetry_ppm=0", "realism.gyro_scale_factor_ppm=5")
    asym = position_error("realism.gyro_scale_factor_ppm=0", "realism.gyro_scale_asymmetry_ppm=5")
    assert sym > 10 * asym and sym > 50.0


# ---------------------------------------------------------------- misalignment
def test_misalignment_cross_axis_rate_is_the_input_turned_by_the_angles():
    sc, u = errors("realism.sources=[misalignment]", "faults=none", n=2)
    d = torch.tensor([2.0, -3.0, 1.5], dtype=torch.float64) * ARCSEC
    pure = torch.stack([d[2], -d[1], -d[2], d[0], d[1], -d[0]])  # the triad turned by δ
    from drinsgen.model.realism import misalignment_matrix
    u.triad_matrix[:, 0] = misalignment_matrix(pure)  # gyro 1's triad
    e = u.sensor_errors(steps(0, 18))[0, 2:16, 0:3]  # gyro 1 during the Z+ flip
    r = torch.linalg.matrix_exp(skew(d))
    w = torch.tensor([0.0, 0.0, FLIP_RATE], dtype=torch.float64)
    expected = (r.T @ w - w).numpy()  # what a triad turned by δ reads of the flip's rate
    assert np.allclose(e, expected[None], rtol=0, atol=2e-3 * np.abs(expected).max())


# ---------------------------------------------------------------- gimbal and flexure
def _ship_attitude(sc, t):
    return sc.motion.sample(t)["c_bn"]


def test_flexure_enters_the_attitude_difference_one_to_one():
    sc, u = errors("realism.sources=[flexure]", "realism.flexure_dynamic_arcsec=0",
                   "realism.flexure_static_arcsec=30", "trajectory=cruise", "faults=none", n=3)
    t = steps(3001, 200)
    u.sensor_errors(t - 1)
    z = u.observation_errors(t)
    w = 2 * math.pi / 86400.0
    beta = u.flex_static[:, None] + u.flex_diurnal[:, None] * np.sin(w * t.numpy()[None, :, None] + u.flex_phase[:, None])
    c1 = _ship_attitude(sc, t)
    c2 = c1 @ torch.linalg.matrix_exp(skew(torch.from_numpy(beta)))  # system 2's base turned by β
    expected = attitude_error(c1.expand_as(c2), c2).numpy()
    assert np.allclose(z[..., :3], expected, rtol=0, atol=1e-3 * np.abs(expected).max())
    assert np.abs(z[..., 3:]).max() == 0.0  # no lever arm: the velocity difference is untouched


def test_wave_flexure_has_the_configured_variance_and_autocorrelation():
    sc, u = errors("realism.sources=[flexure]", "realism.flexure_static_arcsec=0",
                   "realism.flexure_diurnal_arcsec=0", "trajectory=moored", "faults=none", n=4)
    n, chunk = 40_000, 4000
    zs = []
    for k0 in range(0, n, chunk):
        t = steps(k0 + 1, chunk)
        u.sensor_errors(t - 1)
        zs.append(u.observation_errors(t)[..., :3])
    c = _ship_attitude(sc, steps(1, 1))[0].numpy()
    beta = np.einsum("ji,bkj->bki", c, np.concatenate(zs, 1)) / ARCSEC  # back to body axes
    assert np.std(beta) == pytest.approx(sc.realism.flexure_dynamic_arcsec, rel=0.05)
    x = beta - beta.mean(1, keepdims=True)
    acf = [np.mean(x[:, :n - k] * x[:, k:]) / np.mean(x * x) for k in range(12)]
    assert np.allclose(acf, flexure_autocorrelation(np.arange(12.0), sc.realism.flexure_period_s,
                                                    sc.realism.flexure_damping), atol=0.06)


def test_gimbal_errors_enter_through_each_systems_encoder_derived_attitude():
    sc, u = errors("realism.sources=[gimbal]", "realism.encoder_resolution_arcsec=0",
                   "trajectory=cruise", "faults=none", n=3)
    t = steps(5.0, 300)
    u.sensor_errors(t - 1)
    z = u.observation_errors(t)[..., :3]
    nominal = NominalModel(sc)
    c_bn = _ship_attitude(sc, t)
    ships = []
    for s in (0, 1):  # Ĉ_b^n = C_s^n (M Ĉ_s^b)ᵀ, Ĉ_s^b from the readings, C_s^n the true one
        alpha, beta = sc.rotation.encoder_angles(t - sc.offsets_s[s])
        e = torch.from_numpy(u.encoder_bias[:, s])
        nu = torch.from_numpy(u.nonorth[:, s])
        m = nominal.mount[s]
        true_sb = axis_rotation(0, alpha) @ torch.linalg.matrix_exp(skew(nu))[:, None] @ axis_rotation(2, beta)
        read_sb = axis_rotation(0, alpha + e[:, :1]) @ axis_rotation(2, beta + e[:, 1:])
        c_sn = c_bn @ m @ true_sb
        ships.append(c_sn @ (m @ read_sb).transpose(-1, -2))
    expected = attitude_error(ships[0], ships[1]).numpy()
    assert np.abs(expected).max() > 2 * ARCSEC
    assert np.allclose(z, expected, rtol=0, atol=2e-3 * np.abs(expected).max())


# ---------------------------------------------------------------- thermal and flicker
def test_thermal_transient_decays_with_its_time_constant():
    sc, u = errors("realism.sources=[thermal]", "faults=none", n=2)
    tau = sc.realism.thermal_time_constant_h * 3600.0
    e0, e1 = (u.sensor_errors(steps(t, 1))[:, 0] for t in (0.0, tau))
    assert np.allclose(e1 / e0, math.exp(-1.0), rtol=1e-3)
    assert np.std(u.thermal[:, :6]) / DPH == pytest.approx(sc.realism.gyro_thermal_dph, rel=0.9)


def test_flicker_bias_has_the_configured_allan_floor():
    sc, u = errors("realism.sources=[flicker]", "faults=none", n=4)
    # one step per flicker interval: the held value of each 10 s interval, over 3·10⁶ s
    n = 300_000
    y = np.concatenate([u.sensor_errors(torch.arange(k0, k0 + 30_000, dtype=torch.float64) * FLICKER_STEP_S)
                        for k0 in range(0, n, 30_000)], 1)
    gyros = y[..., :6].transpose(0, 2, 1).reshape(-1, n) / DPH
    accs = y[..., 6:].transpose(0, 2, 1).reshape(-1, n) / UG

    def adev(series, m):  # overlapping Allan deviation at T = m·10 s
        c = np.cumsum(series, 1)
        means = (c[:, m:] - c[:, :-m]) / m
        return np.sqrt(0.5 * np.mean((means[:, m:] - means[:, :-m]) ** 2))
    for series, floor in ((gyros, sc.realism.gyro_flicker_dph), (accs, sc.realism.acc_flicker_ug)):
        values = np.array([adev(series, m) for m in (30, 100, 300, 1000, 3000)])  # 300 s … 3·10⁴ s
        assert np.all(np.abs(values / floor - 1.0) < 0.15), values / floor
        slope = np.polyfit(np.log10([30, 100, 300, 1000, 3000]), np.log10(values), 1)[0]
        assert abs(slope) < 0.05  # flicker: flat, against ±1/2 for white and random walk


# ---------------------------------------------------------------- data faults
def test_lost_epochs_are_held_and_outliers_are_marked_in_the_rate_configured():
    sc, u = errors("realism.sources=[data]", "realism.repeat_probability=0.01",
                   "realism.outlier_probability=0.005", "faults=none", n=8)
    rng = np.random.default_rng(0)
    n = 20_000
    z = rng.standard_normal((8, n, 9)) * u.nominal.obs_sigma_si.numpy()
    out = np.concatenate([(u.sensor_errors(steps(k, 5000) - 1), u.observe(z[:, k:k + 5000], steps(k + 1, 5000)))[1]
                          for k in range(0, n, 5000)], 1)
    held = np.all(out[:, 1:] == out[:, :-1], axis=-1)
    assert held.mean() == pytest.approx(0.01, rel=0.15)
    jump = np.abs(out - z) / u.nominal.obs_sigma_si.numpy()
    outliers = (jump > 5).any(-1) & ~np.concatenate([np.zeros((8, 1), bool), held], 1)
    assert outliers.mean() == pytest.approx(0.005, rel=0.25)
    assert np.isclose(jump[outliers].max(), sc.realism.outlier_sigma, rtol=0.5)


# ---------------------------------------------------------------- fault kinds
def fault(kind, magnitude, sensor="gyro1_z", onset=100.0, *overrides, n=4):
    return errors("realism.sources=[]", "faults=single", f"faults.kind={kind}", f"faults.sensor={sensor}",
                  f"faults.magnitude={magnitude}", f"faults.onset_s={onset}", *overrides, n=n)


def test_sf_step_is_seen_only_while_the_sensor_turns():
    sc, u = fault("sf_step", 200.0, "gyro1_z", 0.0)
    e = u.sensor_errors(steps(0, 100))[:, :, 2]
    assert np.allclose(e[:, 2:16], 200e-6 * FLIP_RATE, rtol=1e-3)  # the Z+ flip
    assert np.abs(e[:, 20:78]).max() < 200e-6 * 7.3e-5 * 1.01  # the stop: Earth rate only


def test_noise_fault_multiplies_the_white_noise_density():
    sc, u = fault("noise", 5.0, "acc1_x", 1000.0)
    e = u.sensor_errors(steps(0, 20_000))[:, :, 6]
    assert np.all(e[:, :1000] == 0)
    sigma = sc.imu.white_density_si[6] / math.sqrt(sc.dt_s)
    # the added noise has variance (k² − 1)σ²: with the sensor's own, k² times the nominal
    assert np.var(e[:, 1000:]) / sigma ** 2 + 1.0 == pytest.approx(25.0, rel=0.03)


def test_intermittent_fault_has_the_configured_duty_cycle():
    sc, u = fault("intermittent", 0.1, "gyro2_x", 500.0, "duration_h=400", n=4)
    t = steps(0, 400 * 3600)[::10]
    e = np.stack([u.fault_active(b, t.numpy()) for b in range(4)])
    values = u.sensor_errors(steps(500, 2000))[:, :, 3]
    assert set(np.unique(np.round(values / DPH, 12))) <= {0.0, 0.1}
    assert values[:, 0].tolist() == [0.1 * DPH] * 4  # on at the labelled onset
    assert not e[:, t.numpy() < 500].any()
    duty = e[:, t.numpy() >= 500].mean()
    assert duty == pytest.approx(sc.faults.on_s / (sc.faults.on_s + sc.faults.off_s), abs=0.03)


def test_spikes_last_spike_s_at_the_configured_spacing():
    sc, u = fault("spikes", 500.0, "acc2_y", 300.0, "duration_h=200", n=2)
    on = u.fault_active(0, np.arange(0, 200 * 3600, 1.0))
    starts = np.nonzero(np.diff(on.astype(int)) == 1)[0] + 1
    ends = np.nonzero(np.diff(on.astype(int)) == -1)[0] + 1
    assert starts[0] == 300
    assert np.all(ends[:len(starts)] - starts[:len(ends)] == sc.faults.spike_s)
    assert np.diff(starts).mean() == pytest.approx(sc.faults.spike_interval_s, rel=0.15)


def test_random_walk_fault_has_its_one_sigma_after_an_hour():
    sc, u = fault("random_walk", 0.05, "gyro1_y", 0.0, n=400)
    walk = np.concatenate([u.sensor_errors(steps(k, 600))[:, :, 1] for k in range(0, 3601, 600)], 1)
    assert np.all(walk[:, 0] == 0)
    assert np.std(walk[:, 3600]) / DPH == pytest.approx(0.05, rel=0.1)
    assert np.std(walk[:, 900]) / np.std(walk[:, 3600]) == pytest.approx(0.5, rel=0.15)


def test_sweep_labels_cover_kinds_and_magnitudes_log_uniformly():
    rc = run_config("experiment=realistic", "n_trajectories=4000")
    lab = draw_labels(rc.scenario.faults, 0, range(4000), 1.0)
    fault = lab.sensor >= 0
    assert fault.mean() == pytest.approx(0.8, abs=0.03)
    assert set(lab.kinds[fault]) == set(KINDS) and set(lab.kinds[~fault]) == {"none"}
    gyro_step = fault & (lab.sensor < 6) & (lab.kinds == "step")
    logm = np.log10(np.abs(lab.magnitude[gyro_step]))
    lo, hi = np.log10(rc.scenario.faults.gyro_range_dph)
    assert logm.min() >= lo and logm.max() <= hi
    assert np.histogram(logm, 4, (lo, hi))[0].min() > 0.6 * gyro_step.sum() / 4  # uniform in log
    assert (lab.magnitude[gyro_step] < 0).mean() == pytest.approx(0.5, abs=0.1)
    lo_h, hi_h = rc.scenario.faults.onset_window_h
    assert np.all((lab.onset_s[fault] >= lo_h * 3600) & (lab.onset_s[fault] <= hi_h * 3600))


# ---------------------------------------------------------------- both fidelities, both backends
def test_compiled_truth_equals_the_reference_with_every_source_and_kind():
    rc = run_config("experiment=realistic", "duration_h=0.5", "faults.onset_window_h=[0.01,0.1]",
                    "faults.fault_fraction=1")
    idx = list(range(14))
    out = {}
    for backend in ("compiled", "torch"):
        truth = make_truth(rc.scenario, idx, steps=stages(backend).truth)
        nominal = NominalModel(rc.scenario)
        out[backend] = np.concatenate([truth.step_chunk(c)[1].numpy() for c in nominal.chunks()], 1)
    assert np.isfinite(out["compiled"]).all()
    assert np.abs(out["compiled"] - out["torch"]).max() <= 1e-9 * np.abs(out["torch"]).max()


def test_unmodelled_errors_do_not_depend_on_batch_or_chunk():
    def z(indices, chunk_s):
        rc = run_config("experiment=realistic", "duration_h=0.4", "faults.onset_window_h=[0.01,0.1]",
                        f"sim.chunk_s={chunk_s}")
        truth, nominal = make_truth(rc.scenario, indices, steps=rc.implementation.truth), NominalModel(rc.scenario)
        return np.concatenate([truth.step_chunk(c)[1].numpy() for c in nominal.chunks()], 1)
    whole = z(list(range(6)), 300)
    part = z([4, 5], 77)
    assert np.array_equal(whole[4:], part)


def test_compiled_sums_equal_the_reference_bit_for_bit():
    rc = run_config("experiment=realistic", "faults.fault_fraction=1", "faults.onset_window_h=[0.01,0.02]")
    sc = rc.scenario
    lab = draw_labels(sc.faults, sc.seed, range(40), sc.dt_s)
    pair = [UnmodelledErrors(sc, range(40), lab, steps=stages(b).truth) for b in ("torch", "compiled")]
    z = np.random.default_rng(3).standard_normal((40, 300, 9)) * 1e-5
    for k0 in (0, 300):
        t = steps(k0, 300)
        e = [u.sensor_errors(t) for u in pair]
        o = [u.observe(z, t + 1) for u in pair]
        assert np.array_equal(e[0], e[1]) and np.abs(e[0]).max() > 0
        assert np.array_equal(o[0], o[1])


def test_compiled_recursions_equal_their_references_bit_for_bit():
    """The flicker's components and the wave flexure's filter, kernel against reference on
    inputs spanning decades, over calls that carry their state (none, one or many steps)."""
    from drinsgen.model.realism import FLICKER_TAUS_S, flexure_ar2
    from drinsgen.truth.unmodelled import (flexure_filter_compiled, flexure_filter_reference,
                                           flicker_steps_compiled, flicker_steps_reference)
    rng = np.random.default_rng(5)
    decay = np.exp(-FLICKER_STEP_S / np.asarray(FLICKER_TAUS_S))
    scale = rng.uniform(0.1, 10.0, (12, len(decay))) * 10.0 ** rng.integers(-9, -3, (12, 1))
    start = rng.standard_normal((9, 12, len(decay))) * scale
    states = [start.copy(), start.copy()]
    for m in (30, 0, 17):
        w = rng.standard_normal((9, m, 12, len(decay)))
        tables = [np.full((9, 12, m + 1), np.nan) for _ in states]
        flicker_steps_reference(decay, scale, w, states[0], tables[0])
        flicker_steps_compiled(decay, scale, w, states[1], tables[1])
        assert np.array_equal(tables[0], tables[1]) and np.array_equal(states[0], states[1])
    assert (states[0] != start).all()  # advanced in place
    a1, a2, c = flexure_ar2(2.0 * ARCSEC, 8.0, 0.1, 1.0)
    b, a = np.array([c]), np.array([1.0, -a1, -a2])
    zi = [rng.standard_normal((5, 3, 2)) * 1e-5] * 2
    for n in (300, 1, 77):
        x = rng.standard_normal((5, 3, n))
        (y0, z0), (y1, z1) = flexure_filter_reference(b, a, x, zi[0]), flexure_filter_compiled(b, a, x, zi[1])
        assert np.array_equal(y0, y1) and np.array_equal(z0, z1)
        assert np.abs(y0).max() > 0
        zi = [z0, z1]


@pytest.mark.slow
def test_both_fidelities_take_the_unmodelled_errors_alike():
    """What the sources change in z (sources on minus off, same seeds) through the strapdown
    mechanisations and through the error model: the same to 5 % of its size (scale factor,
    misalignment, thermal and flicker through the sensors, gimbal and flexure on the
    observation; the data faults left out, being the same samples in both)."""
    sources = "realism.sources=[scale_factor,misalignment,gimbal,thermal,flicker,flexure]"

    def z(fidelity, *more):
        rc = run_config(f"fidelity={fidelity}", "sim.imu_rate_hz=50", "faults=none", "duration_h=0.25",
                        "trajectory=cruise", "realism=marine", *more)
        truth, nominal = make_truth(rc.scenario, [0, 1], steps=rc.implementation.truth), NominalModel(rc.scenario)
        return np.concatenate([truth.step_chunk(c)[1].numpy() for c in nominal.chunks()], 1)
    change = {f: z(f, sources) - z(f, "realism.sources=[]") for f in ("error_state", "strapdown")}
    for rows in (slice(0, 3), slice(3, 5)):  # attitude, then velocity difference
        size = np.abs(change["error_state"][..., rows]).max()
        assert size > 0
        assert np.abs(change["strapdown"][..., rows] - change["error_state"][..., rows]).max() < 0.05 * size
