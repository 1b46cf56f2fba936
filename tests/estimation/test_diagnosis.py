"""The modified-Bayes diagnosis on synthetic estimate sequences with known answers."""

import numpy as np
import pytest
import torch
from conftest import stages

from drinsgen.estimation.diagnosis import Diagnoser, DiagnosisSettings, diagnosis_function, sliding_min

SETTINGS = DiagnosisSettings(window_s=20.0, confirm_s=30.0, threshold=100.0,
                             sigma0_gyro_dph=0.006, sigma0_acc_ug=80.0)


def run(theta, onset=np.inf, settings=SETTINGS, chunk=None, backend="auto", unit=None):
    B, T, _ = theta.shape
    d = Diagnoser(settings, 1.0, np.full(B, onset), step=stages(backend).diagnosis)
    t = torch.arange(1, T + 1, dtype=torch.float64)
    chunk = chunk or T
    ds, stats = [], []
    for k in range(0, T, chunk):
        ds.append(d.update(theta[:, k:k + chunk], t[k:k + chunk], unit))
        stats.append(d.statistic)
    run.statistic = torch.cat(stats, 1)
    return torch.cat(ds, 1), d.verdicts()


def test_no_fault_statistic_is_zero_when_estimates_sit_on_theta0():
    x = diagnosis_function(torch.zeros(3), torch.zeros(3), torch.ones(3))
    assert torch.equal(x, torch.zeros(3))


def test_step_is_confirmed_after_the_confirmation_time():
    theta = torch.zeros(1, 400, 12, dtype=torch.float64)
    theta[0, 200:, 7] = 2000.0  # acc1_y
    d, v = run(theta, onset=201.0)
    above = (d[0, :, 7] > 100).numpy()
    first = int(np.argmax(above))  # first crossing (0-based sample index; time = index + 1)
    assert above[first:first + 31].all()
    assert v.alarm[0] and v.sensor[0] == 7
    assert v.time_s[0] == first + 1 + 30  # declared time = τ̂ + M
    assert v.n_alarms_pre_onset[0] == 0 and v.post_onset_alarm[0]


def test_a_short_excursion_is_cancelled_by_the_confirmation_stage():
    theta = torch.zeros(1, 400, 12, dtype=torch.float64)
    theta[0, 100:135, 0] = 0.5  # a 35 s excursion: d is above only for part of it
    d, v = run(theta)
    assert (d[0, :, 0] > 100).any()
    assert not v.alarm[0] and v.n_alarms[0] == 0


def test_isolation_picks_the_largest_summed_diagnosis_function():
    theta = torch.zeros(1, 400, 12, dtype=torch.float64)
    theta[0, 200:, 3] = 0.2
    theta[0, 200:, 4] = 0.4
    _, v = run(theta)
    assert v.sensor[0] == 4


@pytest.mark.parametrize("backend", ["compiled", "torch"])
def test_chunking_does_not_change_anything(backend):
    g = torch.Generator().manual_seed(1)
    theta = torch.randn(3, 500, 12, generator=g, dtype=torch.float64) * 0.01
    theta[1, 250:, 9] += 1500.0
    d1, v1 = run(theta, onset=250.0, backend=backend)
    d2, v2 = run(theta, onset=250.0, chunk=37, backend=backend)
    assert torch.equal(d1, d2)
    for name in v1.__dataclass_fields__:
        assert np.array_equal(getattr(v1, name), getattr(v2, name), equal_nan=True)


@pytest.mark.parametrize("confirm_s", [0.0, 1.0, 30.0])
def test_compiled_kernel_reproduces_the_torch_update(confirm_s):
    """The compiled CPU kernel against the eager PyTorch update: d equal to the last bits of
    log, verdicts, counts and scores equal, on steps of every size, false alarms included."""
    g = torch.Generator().manual_seed(3)
    theta = torch.randn(24, 700, 12, generator=g, dtype=torch.float64) * 0.004
    theta[:, 350:, 5] += torch.linspace(0.0, 0.08, 24, dtype=torch.float64).view(-1, 1)
    theta[::5, 100:160, 8] += 900.0  # a pre-onset excursion: false alarms on some runs
    settings = DiagnosisSettings(window_s=20.0, confirm_s=confirm_s, threshold=100.0)
    d_ref, ref = run(theta, onset=351.0, settings=settings, chunk=100, backend="torch")
    s_ref = run.statistic
    d_new, new = run(theta, onset=351.0, settings=settings, chunk=100, backend="compiled")
    assert torch.allclose(d_new, d_ref, rtol=1e-12, atol=1e-12)
    assert torch.allclose(run.statistic, s_ref, rtol=1e-12, atol=1e-12)
    # the confirmation statistic exceeds 1 exactly where the score says an alarm would be
    # confirmed: its maximum over the run is the largest score over its threshold
    assert torch.allclose(s_ref.amax(1), torch.as_tensor(np.maximum(ref.score_pre, ref.score_post)
                                                         .max(1) / 100.0), rtol=1e-12)
    assert ref.n_alarms_pre_onset.sum() > 0 and ref.post_onset_alarm.sum() > 0
    for name in ref.__dataclass_fields__:
        a, b = getattr(ref, name), getattr(new, name)
        if name.startswith("score"):
            assert np.allclose(a, b, rtol=1e-12), name
        else:
            assert np.array_equal(a, b, equal_nan=True), name


@pytest.mark.parametrize("backend", ["torch", "compiled"])
def test_estimates_in_si_with_their_unit_give_the_same_bits(backend):
    """The pipeline passes the filter's SI estimates and the units (deg/h, µg) in SI: the
    same d and verdicts, bit for bit, as the estimates divided beforehand."""
    from drinsgen.model.units import SENSOR_UNIT_SI
    USER_SCALE = torch.tensor(SENSOR_UNIT_SI, dtype=torch.float64)
    g = torch.Generator().manual_seed(5)
    user = torch.randn(8, 500, 12, generator=g, dtype=torch.float64) * 0.004
    user[:, 250:, 3] += 0.08
    si = user * USER_SCALE
    d_a, v_a = run(si / USER_SCALE, onset=251.0, chunk=120, backend=backend)
    d_b, v_b = run(si, onset=251.0, chunk=120, backend=backend, unit=USER_SCALE)
    assert torch.equal(d_a, d_b) and v_a.alarm.sum() == 8
    for name in v_a.__dataclass_fields__:
        assert np.array_equal(getattr(v_a, name), getattr(v_b, name), equal_nan=True), name


@pytest.mark.parametrize("h", [20.0, 80.0, 150.0, 400.0, 1000.0])
def test_roc_score_is_exactly_the_alarm_at_any_threshold(h):
    g = torch.Generator().manual_seed(2)
    theta = torch.randn(16, 600, 12, generator=g, dtype=torch.float64) * 0.002
    steps = torch.linspace(0.02, 0.1, 16, dtype=torch.float64)
    theta[:, 300:, 2] += steps.view(-1, 1)
    _, ref = run(theta, onset=301.0)
    _, at_h = run(theta, onset=301.0,
                  settings=DiagnosisSettings(window_s=20.0, confirm_s=30.0, threshold=h))
    pre_alarm = at_h.n_alarms_pre_onset > 0
    assert np.array_equal(ref.score_pre.max(1) > h, pre_alarm)
    assert np.array_equal(ref.score_post.max(1) > h, at_h.post_onset_alarm)


def test_sliding_min_matches_a_direct_window():
    x = torch.rand(2, 3, 97, dtype=torch.float64)
    for length in (1, 2, 3, 31, 97, 200):
        ref = torch.stack([x[..., max(0, k - length + 1):k + 1].min(-1).values for k in range(97)], -1)
        assert torch.equal(sliding_min(x, length), ref)


def test_one_window_sum_alone_has_the_bits_of_the_sliding_sum():
    """The isolation forms its confirmation-window sums only where an alarm is confirmed;
    each must be the entry of the full sliding sum, bit for bit (an argmax of near-equal
    sums could otherwise pick another sensor)."""
    from drinsgen.estimation.diagnosis import sliding_sum
    from drinsgen.kernels.diagnosis import _sliding_sum_row, _window_sum
    x = np.random.default_rng(4).standard_normal(460) * 10.0 ** np.linspace(-3, 3, 460)
    for length in (1, 2, 3, 60, 64, 161, 300):
        full = np.empty(len(x) - length + 1)
        levels = 1
        while (1 << levels) <= length:
            levels += 1
        _sliding_sum_row(x, length, np.empty((levels, len(x))), full)
        assert np.array_equal(full, sliding_sum(torch.from_numpy(x), length).numpy())
        alone = np.array([_window_sum(x, length, j) for j in range(len(full))])
        assert np.array_equal(alone, full), length


def test_bad_settings_name_the_field():
    with pytest.raises(ValueError, match="diagnosis.window_s"):
        DiagnosisSettings(window_s=1.0).validate(1.0)
    with pytest.raises(ValueError, match="diagnosis.threshold"):
        DiagnosisSettings(threshold=[1.0, 2.0]).validate(1.0)
    for bad in ("100", [100.0] * 11, [[100.0] * 12], float("nan")):
        with pytest.raises(ValueError, match="diagnosis.threshold: one positive number or 12"):
            DiagnosisSettings(threshold=bad)
    with pytest.raises(ValueError, match="diagnosis.threshold"):
        DiagnosisSettings(threshold=[1.0] * 11 + [0.0]).validate(1.0)


def test_a_threshold_is_kept_as_twelve_floats():
    """One value is every sensor's; 12 are kept in sensor order: one form, a tuple of floats,
    whatever was given (an int, a list, a numpy array)."""
    assert DiagnosisSettings(threshold=50).threshold == (50.0,) * 12
    assert DiagnosisSettings(threshold=[50]) == DiagnosisSettings(threshold=50.0)
    given = np.arange(1, 13)
    s = DiagnosisSettings(threshold=given)
    assert s.threshold == tuple(float(v) for v in given) and type(s.threshold[0]) is float
    assert np.array_equal(s.thresholds, given) and s.thresholds.dtype == np.float64
    assert DiagnosisSettings().threshold == (100.0,) * 12  # the paper's h
