"""The ruptures window detector on z: its gain is the closed form (w/4)‖x̄_left − x̄_right‖²
(χ²(9) on white input), it alarms after a hand-built step in the change of z and not
before, and on fault-free runs it alarms at about the rate its threshold was set at."""

import numpy as np
import pytest
import torch
from scipy.stats import chi2

from drinsgen.detection.base import AlarmTracker, DetectorInput, DetectorMeta
from drinsgen.detection.window import (WindowDetector, WindowSettings, fit_window,
                                       fit_window_from_changes, load_window, save_window,
                                       window_gains)

SIGMA = 1e-5  # the hand-built observations' σ (rad)


def _metadata(scale, threshold, settings=WindowSettings(bin_s=60.0, width_s=1800.0)):
    return {"format": "drinsgen-window/1", "settings": settings.__dict__,
            "storage": {"z_every_s": 60.0, "reduce": "mean", "dt_s": 1.0,
                        "observation_sigma": [SIGMA] * 9},
            "scale": list(scale), "decision": {"threshold": threshold},
            "training": {"name": "hand", "config_hash": "0"}}


def _z(dm):
    """z (B, J, 9) SI whose bin-to-bin change is dm (B, J, 9) σ (one sample per bin)."""
    return torch.from_numpy(np.cumsum(dm, 1) * SIGMA)


def _run(det, z, chunk=97):
    """The detector's statistic (B, J) and an AlarmTracker fed with it (onsets +inf)."""
    B, J = z.shape[:2]
    t = torch.arange(1, J + 1, dtype=torch.float64) * 60.0
    det.reset(DetectorMeta(B, 60.0, np.ones(12)))
    tracker = AlarmTracker(np.full(B, np.inf))
    out = []
    for i in range(0, J, chunk):
        s, sensor = det.update(DetectorInput(t[i:i + chunk], z[:, i:i + chunk], {}))
        tracker.update(s, sensor, t[i:i + chunk])
        out.append(s)
    return torch.cat(out, 1).numpy(), tracker


def test_the_gain_is_the_difference_of_the_half_window_means():
    rng = np.random.default_rng(0)
    w = 30
    x = rng.normal(size=(40000, 9))
    g = window_gains(x, w)
    assert g.shape == (len(x) - w + 1,)
    for i in (0, 17, 5000, len(g) - 1):  # window ending at bin i + w − 1
        win = x[i:i + w]
        closed = w / 4 * np.sum((win[:w // 2].mean(0) - win[w // 2:].mean(0)) ** 2)
        np.testing.assert_allclose(g[i], closed, rtol=1e-9)
    # on white input of unit variance the gain is χ²(9): mean 9, upper quantiles alike
    assert abs(g.mean() - 9.0) < 0.5
    assert abs(np.mean(g > chi2.isf(0.05, 9)) - 0.05) < 0.01


def test_it_alarms_after_a_hand_built_step_and_not_before():
    rng = np.random.default_rng(1)
    B, J, onset = 10, 600, 360
    dm = rng.normal(size=(B, J, 9))
    dm[:, onset:, 0] += 4.0  # a constant tilt rate from the onset: a step in Δm
    # a threshold at a per-window tail of 1e-7 of the no-fault χ²(9)
    det = WindowDetector(_metadata(np.ones(9), chi2.isf(1e-7, 9)))
    s, tracker = _run(det, _z(dm))
    w = det.settings.width_bins()
    assert (s[:, :w - 1] == 0).all()  # no full window yet
    over = s > 1
    assert not over[:, :onset].any()
    first = over.argmax(1)
    assert over.any(1).all() and (first >= onset).all() and (first < onset + w // 2).all()
    assert not det.isolates and (tracker.verdicts().sensor == -1).all()


def test_fault_free_runs_alarm_at_about_the_rate_set(tmp_path):
    """The threshold set on fault-free runs at a rate gives about that rate on others."""
    rng = np.random.default_rng(2)
    settings = WindowSettings(bin_s=60.0, width_s=1800.0, false_alarm_per_h=0.1)
    B, J = 100, 24 * 60
    t_end = np.arange(1, J + 1) * 60.0
    fitted = fit_window_from_changes(rng.normal(size=(B, J, 9)), t_end, settings)
    assert fitted["decision"]["false_alarms"] <= 0.1 * B * 24
    det = WindowDetector({**_metadata(fitted["scale"], fitted["decision"]["threshold"], settings)})
    _, tracker = _run(det, _z(rng.normal(size=(B, J, 9))))
    alarms = tracker.verdicts().n_alarms.sum()
    hours = B * 24.0
    assert 0.6 < alarms / (0.1 * hours) < 1.5, alarms  # 240 expected; Poisson sd about 15


def test_fit_and_refusal_on_stored_datasets(tmp_path, tmp_path_factory):
    from conftest import run_config

    from drinsgen.io.data import open_dataset
    from drinsgen.pipeline import run_shard
    norm = "filter.normalisation=[0.245,0.243,0.247,0.0376,0.0376,1.59,1.26,0.996,0.997]"
    out = tmp_path_factory.mktemp("window-ff")
    run_shard(run_config("n_trajectories=3", "duration_h=2", "faults=none", "store.reduce=mean",
                         norm, output_dir=str(out)))
    ds = open_dataset(str(out))
    det = fit_window(ds, WindowSettings(width_s=1200.0, false_alarm_per_h=0.5))
    path = save_window(str(tmp_path / "w.json"), det)
    back = load_window(path, ds)
    assert back.metadata["training"]["fault_free_runs"] == 3
    assert back.threshold == det.threshold > 0 and len(back.scale) == 9
    other = tmp_path_factory.mktemp("window-sampled")
    run_shard(run_config("n_trajectories=1", "duration_h=0.5", "faults=none", norm,
                         output_dir=str(other)))
    with pytest.raises(ValueError, match="fitted on observations stored with reduce=mean; "
                                         "dataset .* has reduce=sample"):
        load_window(path, open_dataset(str(other)))
    with pytest.raises(ValueError, match=r"window.width_s: 90; allowed: an even number"):
        fit_window(ds, WindowSettings(width_s=90.0))
    (tmp_path / "foreign.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="not a drinsgen window-detector file"):
        load_window(str(tmp_path / "foreign.json"))
