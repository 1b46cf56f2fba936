"""The built-in detectors and the tracker that scores them, on cases whose answer is known."""

import h5py
import numpy as np
import pytest
import torch
from scipy.stats import chi2 as chi2_dist

from drinsgen.detection import AlarmTracker, DetectorInput, DetectorMeta
from drinsgen.detection.chi2 import Chi2Detector
from drinsgen.detection.cusum import CusumDetector, page_compiled, page_reference
from drinsgen.detection.settings import Chi2Settings, CusumSettings
from drinsgen.estimation.diagnosis import update_compiled
from drinsgen.io.definitions import first_passages
from drinsgen.pipeline import run_shard

SIGMA0 = np.array([0.006] * 6 + [80.0] * 6)


def feed(detector, t_s, chunk=250, **filters):
    """Run ``detector`` over per-step series (B, T, …) in chunks; the (B, T) outputs."""
    B, T = next(iter(filters.values())).shape[:2]
    detector.reset(DetectorMeta(B, float(t_s[1] - t_s[0]), SIGMA0))
    stats, sensors = [], []
    for k0 in range(0, T, chunk):
        sl = slice(k0, min(T, k0 + chunk))
        inp = DetectorInput(torch.as_tensor(t_s[sl]), None,
                            {"kf": {k: torch.as_tensor(v[:, sl]) for k, v in filters.items()},
                             "rnstf": {k: torch.as_tensor(v[:, sl]) for k, v in filters.items()}})
        s, who = detector.update(inp)[:2]
        stats.append(s)
        sensors.append(who)
    return torch.cat(stats, 1).numpy(), torch.cat(sensors, 1).numpy()


def test_tracker_verdicts_and_first_passages_of_a_hand_built_series():
    t = np.arange(1, 11) * 10.0
    s = np.array([[0, 2, 0, 0, 0, 3, 3, 0, 0, 0],      # false alarm at 20 s, detection at 60 s
                  [0, 0, 0, 0, 0, 0, 0, 0, 0.5, 0],    # quiet
                  [0, 0, 0, 0, 0, 0, 0, 0, 0, 0]], float)
    who = np.array([[1] * 10, [2] * 10, [3] * 10]).astype(np.int64)
    who[0, 5:] = 4
    onset = np.array([50.0, 40.0, np.nan])
    tr = AlarmTracker(onset, levels=[0.4, 1.0, 2.5])
    tr.update(torch.as_tensor(s[:, :4]), torch.as_tensor(who[:, :4]), torch.as_tensor(t[:4]))
    tr.update(torch.as_tensor(s[:, 4:]), torch.as_tensor(who[:, 4:]), torch.as_tensor(t[4:]))
    v = tr.verdicts()
    assert list(v.alarm) == [True, False, False] and v.sensor[0] == 1 and v.time_s[0] == 20.0
    assert v.post_onset_alarm[0] and v.post_onset_sensor[0] == 4 and v.post_onset_time_s[0] == 60.0
    assert list(v.n_alarms) == [2, 0, 0] and list(v.n_alarms_pre_onset) == [1, 0, 0]
    assert list(v.score_pre) == [2.0, 0.0, 0.0] and list(v.score_post) == [3.0, 0.5, 0.0]
    c = tr.curve()
    np.testing.assert_array_equal(c.first_pre_s[0], [20.0, 20.0, np.nan])
    np.testing.assert_array_equal(c.first_post_s[0], [60.0, 60.0, 60.0])
    np.testing.assert_array_equal(c.first_post_s[1], [90.0, np.nan, np.nan])
    # the chunked passages are those of the whole series at once
    a, b = first_passages(s, t, onset, [0.4, 1.0, 2.5])
    np.testing.assert_array_equal(a, c.first_pre_s)
    np.testing.assert_array_equal(b, c.first_post_s)


def test_the_bayes_detector_reproduces_the_diagnoser():
    """Through the tracker, the modified-Bayes detector (the protocol's implementation, which
    the offline runner uses) gives the Diagnoser's own verdicts (alarms, sensors, times,
    counts) and its statistic is the Diagnoser's confirmation statistic, whose maxima are the
    per-sensor scores over h."""
    from drinsgen.detection import BayesDetector
    from drinsgen.estimation.diagnosis import Diagnoser, DiagnosisSettings
    g = torch.Generator().manual_seed(5)
    B, T = 24, 900
    theta = torch.randn(B, T, 12, generator=g, dtype=torch.float64) * 0.004
    theta[:, 400:, 2] += torch.linspace(0.0, 0.1, B, dtype=torch.float64).view(-1, 1)
    theta[::4, 100:170, 9] += 1200.0  # pre-onset excursions: false alarms, then detections
    settings = DiagnosisSettings(window_s=20.0, confirm_s=30.0, threshold=100.0)
    onset = np.full(B, 401.0)
    t = torch.arange(1, T + 1, dtype=torch.float64)
    diag = Diagnoser(settings, 1.0, onset, step=update_compiled)
    det = BayesDetector("rnstf_bayes", "rnstf", settings, update_compiled)
    det.reset(DetectorMeta(B, 1.0, SIGMA0))
    tracker = AlarmTracker(onset)
    for k in range(0, T, 128):
        sl = slice(k, k + 128)
        diag.update(theta[:, sl], t[sl])
        s, who, state = det.update(DetectorInput(t[sl], None, {"rnstf": {"theta": theta[:, sl]}}))
        assert torch.allclose(s, diag.statistic, rtol=1e-12, atol=1e-12)
        tracker.update(s, who, t[sl], state)
    ref, got = diag.verdicts(), tracker.verdicts()
    for k in ("alarm", "sensor", "time_s", "post_onset_alarm", "post_onset_sensor",
              "post_onset_time_s", "n_alarms", "n_alarms_pre_onset"):
        np.testing.assert_array_equal(getattr(ref, k), getattr(got, k), err_msg=k)
    assert ref.n_alarms_pre_onset.sum() > 0 and ref.post_onset_alarm.sum() > 5
    np.testing.assert_allclose((ref.score_pre / 100.0).max(1), got.score_pre, rtol=1e-12)
    np.testing.assert_allclose((ref.score_post / 100.0).max(1), got.score_post, rtol=1e-12)


def test_the_pass_stores_every_detector_beside_the_papers_verdicts(make_run_config):
    rc = make_run_config("faults=paper_mc", "faults.onset_window_h=[0.1,0.3]", "duration_h=0.6",
                         "n_trajectories=24", "detectors=[stf_bayes,chi2]")
    path = run_shard(rc).path
    with h5py.File(path, "r") as f:
        v, d = f["verdicts"], f["detectors/rnstf_bayes"]
        assert sorted(f["detectors"]) == ["chi2", "rnstf_bayes", "stf_bayes"]
        for k in ("alarm", "sensor", "time_s", "n_alarms_pre_onset"):
            np.testing.assert_array_equal(v[k][...], d[k][...], err_msg=k)
        assert d["alarm"][...].sum() > 5  # the case is not vacuous
        # the operating curve at level 1 is the verdict: the first post-onset passage of the
        # statistic over 1 is the first post-onset confirmed alarm
        levels = d["curve/levels"][...]
        g = int(np.argmin(np.abs(levels - 1.0)))
        np.testing.assert_array_equal(d["curve/first_post_s"][:, g], d["post_onset_time_s"][...])
        # the per-interval maxima of the statistic: above 1 in an interval exactly where the
        # statistic passed 1 in it, so the first such interval after the onset holds the
        # first post-onset alarm
        m, grid, onset = d["statistic_max"][...], f["time_s"][...], f["labels/fault_time_s"][...]
        assert m.shape == (24, len(grid))
        np.testing.assert_allclose(np.nanmax(m, 1), np.fmax(d["score_pre"][...], d["score_post"][...]))
        hit = d["post_onset_alarm"][...]
        after = (m > 1) & (grid[None, :] >= onset[:, None])
        k = np.argmax(after, 1)
        assert (after.any(1) == hit).all()
        post = d["post_onset_time_s"][...]
        assert ((grid[k] - 60.0 < post) & (post <= grid[k]))[hit].all()
        # the same test behind another filter is another detector: close, not identical
        s = f["detectors/stf_bayes"]
        assert (s["post_onset_alarm"][...] == d["post_onset_alarm"][...]).mean() > 0.8


def test_chi2_exceeds_its_threshold_with_probability_alpha_on_consistent_innovations():
    """NIS of a consistent filter: iid χ²(9) per step.  At window ends k = N, 2N, … (disjoint
    windows) the statistic exceeds 1 with probability α = rate · window / 3600."""
    settings = Chi2Settings(window_s=20.0, false_alarm_per_h=36.0)  # α = 0.2: measurable
    rng = np.random.default_rng(1)
    B, T = 4000, 200
    nis = rng.chisquare(9, size=(B, T))
    theta = np.zeros((B, T, 12))
    s, _ = feed(Chi2Detector(settings), np.arange(1, T + 1) * 1.0, nis=nis, theta=theta)
    ends = s[:, 19 + 120::20]  # the disjoint 20-step windows' ends, declared 120 s late
    assert (s[:, 120:][:, (np.arange(T - 120) + 1) % 20 != 0] == 0).all()  # decided there only
    alpha = 36.0 * 20.0 / 3600.0
    assert abs((ends > 1).mean() - alpha) < 4 * np.sqrt(alpha * (1 - alpha) / ends.size)
    # the threshold is the χ²(9N) quantile at α, scipy.stats' to the bit (the datasets
    # record it)
    det = Chi2Detector(settings)
    det.reset(DetectorMeta(1, 1.0, SIGMA0))
    assert det.critical == chi2_dist.isf(alpha, 9 * 20)


def test_chi2_on_interval_means_keeps_its_nominal_rate():
    """Stored with store.reduce=mean, a sample is the mean of w steps' NIS: w times it is
    χ²(9w), and the window over N stored samples is χ²(9wN) at the same nominal rate."""
    settings = Chi2Settings(window_s=120.0, false_alarm_per_h=6.0, isolation_lag_s=60.0)
    rng = np.random.default_rng(4)
    B, T, w = 20000, 12, 60  # 12 one-minute means: six disjoint 2-min windows per run
    nis = rng.chisquare(9 * w, size=(B, T)) / w
    det = Chi2Detector(settings)
    det.reset(DetectorMeta(B, 60.0, SIGMA0, steps_per_sample=w, sample_is_mean=True))
    s, _ = det.update(DetectorInput(torch.arange(1, T + 1) * 60.0, None,
                                    {"kf": {"nis": torch.as_tensor(nis),
                                            "theta": torch.zeros(B, T, 12, dtype=torch.float64)}}))
    ends = s.numpy()[:, 2::2]  # window ends at samples 2, 4, …, declared one sample late
    alpha = 6.0 * 120.0 / 3600.0
    assert abs((ends > 1).mean() - alpha) < 4 * np.sqrt(alpha * (1 - alpha) / ends.size)


def test_detector_state_follows_the_inputs_device():
    """The detectors keep their state where their inputs are (a filter on CUDA): here on the
    'meta' device, which has shapes and no values, so any CPU tensor in the way fails."""
    B, T = 3, 40
    for det, rows in ((Chi2Detector(Chi2Settings(window_s=10.0, isolation_lag_s=5.0)), "nis"),
                      (CusumDetector(CusumSettings(settle_s=0.0)), "theta")):
        det.reset(DetectorMeta(B, 1.0, SIGMA0))
        inp = {"nis": torch.empty(B, T, dtype=torch.float64, device="meta"),
               "theta": torch.empty(B, T, 12, dtype=torch.float64, device="meta")}
        s, who = det.update(DetectorInput(torch.arange(1, T + 1, dtype=torch.float64, device="meta"),
                                          None, {"kf": inp, "rnstf": inp}))
        assert s.device.type == "meta" and who.shape == (B, T), rows


def test_chi2_detects_a_burst_and_names_the_sensor_that_moved():
    rng = np.random.default_rng(2)
    B, T = 8, 1500
    nis = rng.chisquare(9, size=(B, T))
    nis[:, 600:700] *= 4.0  # the fault's innovation burst
    theta = rng.normal(0, 0.3, size=(B, T, 12)) * SIGMA0
    theta[:, 600:, 7] += 20 * SIGMA0[7] * np.minimum(1.0, (np.arange(T - 600) / 100.0))
    s, who = feed(Chi2Detector(Chi2Settings()), np.arange(1, T + 1) * 1.0, nis=nis, theta=theta)
    tr = AlarmTracker(np.full(B, 600.0))
    tr.update(torch.as_tensor(s), torch.as_tensor(who), torch.arange(1, T + 1, dtype=torch.float64))
    v = tr.verdicts()
    assert v.alarm.all() and (v.n_alarms_pre_onset == 0).all()
    # declared 120 s (the isolation lag) after a crossing within seconds of the burst
    # (the first window end, at a multiple of 120 s, after the burst's start)
    assert (v.sensor == 7).all() and (v.time_s > 720).all() and (v.time_s <= 840).all()


def test_cusum_delay_is_threshold_over_excess_shift():
    """A step of δ = 10 σ_0 in sensor 3 against κ = 5: Page's statistic grows at (δ − κ) per
    second, so it crosses h = 600 σ_0·s after 600 / 5 = 120 s; the noise-only sensors, with
    |u| well below κ, never accumulate."""
    B, T, onset = 4, 3600, 2400
    rng = np.random.default_rng(3)
    theta = rng.uniform(-1, 1, size=(B, T, 12)) * SIGMA0  # |u| ≤ 1 < κ
    theta[:, onset:, 3] += 10 * SIGMA0[3]
    t = np.arange(1, T + 1) * 1.0
    s, who = feed(CusumDetector(CusumSettings(settle_s=0.0)), t, theta=theta)
    first = np.argmax(s > 1, 1)
    delay = t[first] - t[onset]
    assert (np.abs(delay - 120.0) <= 2 * 1.0).all()  # δ varies by ±1 σ_0 with the noise
    assert (who[np.arange(B), first] == 3).all()
    assert (s[:, :onset] == 0).all()


def test_cusum_restarts_after_each_alarm():
    """Page's repeated test: after an alarm the sums restart from zero, so a persistent step of
    δ − κ = 5 σ_0 alarms again every h / (δ − κ) = 120 s (one step each, the statistic then
    back under 1), instead of one alarm that never clears."""
    B, T, onset = 2, 3600, 1200
    theta = np.zeros((B, T, 12))
    theta[:, onset:, 7] = 10 * SIGMA0[7]
    t = np.arange(1, T + 1) * 1.0
    s, _ = feed(CusumDetector(CusumSettings(settle_s=0.0)), t, theta=theta)
    on = s > 1
    rising = np.flatnonzero(on[0] & ~np.concatenate([[False], on[0, :-1]]))
    assert on[0].sum() == len(rising) > 15  # every alarm lasts one step
    np.testing.assert_allclose(np.diff(rising), 121.0, atol=1.0)  # h/(δ−κ) s, then the alarming step
    assert rising[0] - onset == pytest.approx(120.0, abs=1.0)


def test_cusum_kernel_gives_the_reference_bits():
    """The compiled recursion against the eager one, bit for bit, on estimates that alarm
    and restart in some runs, stay quiet in others, settle at the start, tie at zero across
    the twelve sums (the first sensor is named) and carry a NaN in one run."""
    rng = np.random.default_rng(21)
    B, T, onset = 37, 900, 400
    theta = rng.normal(0, 2.0, size=(B, T, 12)) * SIGMA0
    theta[: B // 2, onset:, 5] += 9 * SIGMA0[5]      # a step: alarms and restarts
    theta[B // 2: B - 5, onset:, 10] -= 6 * SIGMA0[10]  # the other sign
    theta[-1, 700, 3] = np.nan
    t = np.arange(1, T + 1) * 1.0
    settings = CusumSettings(settle_s=150.0, threshold_sigma_s=200.0)
    (s_ref, who_ref), (s_jit, who_jit) = (
        feed(CusumDetector(settings, page), t, chunk=113, theta=theta)
        for page in (page_reference, page_compiled))
    assert (s_ref > 1).sum(1)[: B // 2].min() >= 2 and (s_ref[:, :149] == 0).all()  # restarts; settling
    assert np.isnan(s_ref[-1, 700:]).any() and (who_ref == 0).any()
    np.testing.assert_array_equal(s_jit, s_ref)
    np.testing.assert_array_equal(who_jit, who_ref)


def test_tracker_curve_over_chunks_is_the_whole_series_first_passages():
    """The tracker searches a chunk only for the runs that pass a new level in it: its curve
    over many chunks is the first passage of every level over the whole series, before and
    after each onset (faulted, fault-free and with the onset between chunks), and its
    interval maxima those of the whole series."""
    rng = np.random.default_rng(5)
    B, n = 9, 2000
    t = np.arange(1, n + 1) * 1.0
    s = np.abs(np.cumsum(rng.normal(size=(B, n)), 1)) / 20 + rng.exponential(0.05, size=(B, n))
    onset = np.array([np.nan, np.inf, 500.5, 731.0, 1000.0, 1999.0, 1.0, 1200.0, 2500.0])
    grid = np.arange(1, 33) * 60.0
    tr = AlarmTracker(onset, grid_s=grid)
    for a in range(0, n, 97):
        b = min(n, a + 97)
        tr.update(torch.as_tensor(s[:, a:b]), torch.zeros(B, b - a, dtype=torch.long), torch.as_tensor(t[a:b]))
    pre, post = first_passages(s, t, onset)
    curve = tr.curve()
    assert np.isfinite(pre).sum() > 100 and np.isfinite(post).sum() > 100
    np.testing.assert_array_equal(curve.first_pre_s, pre)
    np.testing.assert_array_equal(curve.first_post_s, post)
    want = np.stack([s[:, (t > g - 60) & (t <= g)].max(1) for g in grid], 1)
    np.testing.assert_array_equal(tr.statistic_max(), want)


def test_tracker_keeps_the_statistics_maximum_per_stored_interval():
    """Against a brute-force maximum over each interval (t_{k-1}, t_k] of the stored grid,
    whatever the chunks (an interval straddling two chunks, steps past the last stored time)."""
    rng = np.random.default_rng(11)
    B, n = 5, 95
    t = np.arange(1, n + 1) * 1.0
    s = rng.normal(size=(B, n))
    grid = np.arange(1, 10) * 10.0  # 9 intervals of 10 steps; the last 5 steps are not stored
    tr = AlarmTracker(np.full(B, 50.0), grid_s=grid)
    for a, b in ((0, 13), (13, 47), (47, 95)):
        tr.update(torch.as_tensor(s[:, a:b]), torch.zeros(B, b - a, dtype=torch.long), torch.as_tensor(t[a:b]))
    want = np.stack([s[:, (t > g - 10) & (t <= g)].max(1) for g in grid], 1)
    np.testing.assert_array_equal(tr.statistic_max(), want)


@pytest.mark.parametrize("name", ["detectors=[learned]", "detectors=[nonsense]"])
def test_a_detector_the_pass_cannot_run_is_refused_by_name(name):
    from conftest import run_config
    from hydra.errors import ConfigCompositionException
    with pytest.raises((ValueError, ConfigCompositionException)) as e:
        run_config(name)
    assert "detectors" in str(e.value) + str(e.value.__cause__)


def test_the_observations_do_not_depend_on_which_detectors_run(tmp_path):
    """One truth, many detectors: trajectory i's stored observations and the paper's verdicts
    are the same bits whether or not other detectors share the pass."""
    from conftest import run_config
    common = ["faults=paper_mc", "faults.onset_window_h=[0.1,0.2]", "duration_h=0.3",
              "store.every_s=10", "store.z_every_s=1", "filter.normalisation=[1,1,1,1,1,1,1,1,1]"]
    alone = run_shard(run_config(*common, "n_trajectories=4", output_dir=str(tmp_path / "a")))
    shared = run_shard(run_config(*common, "n_trajectories=4", "detectors=[kf_bayes,chi2,cusum]",
                                  output_dir=str(tmp_path / "b")))
    with h5py.File(alone.path, "r") as a, h5py.File(shared.path, "r") as b:
        assert a.attrs["config_hash"] != b.attrs["config_hash"]  # other detectors: another file
        assert a["observations/z"].shape == (4, 1080, 9)
        for name in ("observations/z", "residuals", "verdicts/time_s", "verdicts/sensor"):
            np.testing.assert_array_equal(a[name][...], b[name][...], err_msg=name)
