"""The scoring protocols on hand-built statistics: the quickest-detection conventions, the
time-matched windows against a direct count, and the paired statistics against scipy."""

import numpy as np
import pytest
from hand_built import table_of
from scipy import stats

from drinsgen.evaluate.protocol import (Runs, at_false_alarm_rate, false_share_target, first_alarm,
                                        matched_windows, rates_at, restart, window_auc, window_outcomes,
                                        window_roc)
from drinsgen.evaluate.stats import (bootstrap_difference, holm, mcnemar_exact, poisson_upper_bound,
                                     wilson_interval)
from drinsgen.io.definitions import Verdicts

GRID = np.arange(1, 101) * 10.0  # 100 intervals of 10 s


def runs_of(onsets, duration_s=1000.0):
    onset = np.array([np.inf if o is None else o for o in onsets], np.float64)
    return Runs(onset, np.isfinite(onset), GRID, duration_s, np.arange(len(onsets), dtype=np.int64))


def verdicts(times, sensors=None):
    t = np.array([np.nan if x is None else x for x in times], np.float64)
    alarm = np.isfinite(t)
    s = np.where(alarm, 0 if sensors is None else sensors, -1)
    z = np.zeros(len(t))
    return Verdicts(alarm, s, t, alarm, s, t, alarm.astype(int), np.zeros(len(t), int), z, z)


# --- a false alarm is never a detection ----------------------------------------------

def test_an_alarm_raised_before_the_onset_and_held_across_it_is_a_false_alarm_in_both_protocols():
    runs = runs_of([500.0, None])
    S = np.full((2, len(GRID)), 0.2)
    S[0, 30:80] = 3.0  # raised in (300, 310] s, still on at the onset (500 s) and after
    fa = first_alarm(verdicts([305.0, None]), runs, horizon_s=400.0)
    assert fa["false_alarm"].tolist() == [True, False] and not fa["detected"].any()
    assert np.isnan(fa["delay_s"]).all() and fa["time_on_test_s"][0] == 305.0
    rs = restart(S, runs, horizon_s=400.0)
    assert rs["n_false"].tolist() == [1, 0] and rs["alarm_at_onset"].tolist() == [True, False]
    assert not rs["detected"].any()
    # re-armed: cleared at 800 s, raised again inside the window (≤ 900 s) → a detection
    S[0, 85] = 3.0
    rs = restart(S, runs, horizon_s=400.0)
    assert rs["detected"][0] and rs["delay_s"][0] == 860.0 - 500.0


def test_first_alarm_protocol_splits_at_the_onset_and_the_horizon():
    runs = runs_of([100.0, 100.0, 100.0, 100.0, None])
    fa = first_alarm(verdicts([99.0, 100.0, 350.0, 351.0, 20.0]), runs, horizon_s=250.0)
    assert fa["false_alarm"].tolist() == [True, False, False, False, True]
    assert fa["detected"].tolist() == [False, True, True, False, False]
    assert fa["late"].tolist() == [False, False, False, True, False]
    assert fa["delay_s"][1:3].tolist() == [0.0, 250.0]
    # time on test: to the false alarm, else the exposure (onset; duration when fault-free)
    assert fa["time_on_test_s"].tolist() == [99.0, 100.0, 100.0, 100.0, 20.0]


def test_an_alarm_at_the_last_instant_of_a_fault_free_run_is_a_false_alarm():
    runs = runs_of([None, None])
    fa = first_alarm(verdicts([1000.0, None]), runs, horizon_s=250.0)  # duration 1000 s
    assert fa["false_alarm"].tolist() == [True, False] and not fa["detected"].any()
    assert fa["time_on_test_s"].tolist() == [1000.0, 1000.0]


def test_restart_arl_is_the_quiet_time_over_the_alarms_raised():
    # two fault-free runs: run 0 in alarm over intervals 10-12 and 50, run 1 over 0-1 and 99
    runs = runs_of([None, None])
    S = np.zeros((2, len(GRID)))
    S[0, [10, 11, 12, 50]] = 2.0
    S[1, [0, 1, 99]] = 2.0
    rs = restart(S, runs, horizon_s=100.0)
    assert rs["n_false"].tolist() == [2, 2]
    assert rs["quiet_s"].tolist() == [1000.0 - 40.0, 1000.0 - 30.0]
    quiet_h = (960.0 + 970.0) / 3600
    from drinsgen.evaluate.metrics import restart_metrics
    m = restart_metrics(S, table_of(runs, [-1, -1], [np.nan, np.nan], horizon_s=100.0))
    assert m["arl_false_alarm_h"] == pytest.approx(quiet_h / 4)
    assert m["false_alarms_per_hour"] == pytest.approx(4 / quiet_h)


# --- the time-matched windows ----------------------------------------------------------

def test_a_clock_scores_its_false_alarm_share_and_auc_one_half():
    rng = np.random.default_rng(3)
    onsets = [float(x) for x in rng.uniform(100, 600, 40)] + [None] * 20
    runs = runs_of(onsets)
    clock = np.broadcast_to(0.5 * GRID / 1000.0, (60, len(GRID))).copy()  # never over 1
    w = matched_windows(runs, horizon_s=300.0)
    o = window_outcomes(clock, runs, w)
    tpr, fpr, delay = rates_at(o)
    assert np.allclose(tpr, fpr)  # the same times in positives and negatives
    auc = window_auc(o, w)[0]
    assert 0.4 <= auc <= 0.6 and auc == pytest.approx(0.5)
    assert window_roc(o, w)["auc"] == pytest.approx(0.5)
    share = false_share_target(0.01, 300.0)
    _, t, f, _ = at_false_alarm_rate(tpr, fpr, delay, share)
    assert t[0] <= share and f[0] <= share


def _direct(S, runs, w, level):
    """Per positive: an alarm raised in its window at ``level``, and the share of its negatives
    with one, counted interval by interval."""
    det, share = [], []
    for j, k0, k1, negs in zip(w.positives, w.k0, w.k1, w.negatives):
        def raised(b):
            return any(S[b, k] > level >= (S[b, k - 1] if k > 0 else -np.inf) for k in range(k0, k1))
        det.append(raised(j))
        negs = negs[negs >= 0]
        share.append(np.mean([raised(b) for b in negs]))
    return np.array(det), np.array(share)


def test_window_outcomes_equal_a_direct_count_at_every_level():
    rng = np.random.default_rng(7)
    onsets = [float(x) for x in rng.uniform(50, 700, 12)] + [None] * 6
    runs = runs_of(onsets)
    S = rng.gamma(1.0, 0.5, (18, len(GRID)))
    for j, o in enumerate(onsets):  # a rise after each onset
        if o is not None:
            S[j, int(o // 10) + 3:] += 1.0
    w = matched_windows(runs, horizon_s=250.0, max_negatives=5)
    assert (w.n_negatives == 5).all()
    out = window_outcomes(S, runs, w)
    for g in range(0, len(out["levels"]), 17):
        det, share = _direct(S, runs, w, out["levels"][g])
        assert (out["detected"][:, g] == det).all() and np.allclose(out["false_share"][:, g], share)
    # the windowed AUC equals scikit-learn's on the same weighted maxima
    assert window_auc(out, w)[0] == pytest.approx(window_roc(out, w)["auc"])


def test_negatives_are_fault_free_over_the_window_and_drawn_reproducibly():
    runs = runs_of([100.0, 200.0, 700.0, None, None])
    w = matched_windows(runs, horizon_s=300.0)
    neg = {int(p): sorted(int(x) for x in n if x >= 0) for p, n in zip(w.positives, w.negatives)}
    # run 2's onset (700 s) comes after the windows of runs 0 and 1 end (400, 500 s)
    assert neg == {0: [2, 3, 4], 1: [2, 3, 4], 2: [3, 4]}
    again = matched_windows(runs, horizon_s=300.0)
    assert (again.negatives == w.negatives).all()


# --- the paired statistics ------------------------------------------------------------

def test_mcnemar_is_the_exact_binomial_test_of_the_discordant_runs():
    # a hand-counted table: 7 runs only A gets right, 1 only B, 12 both, 5 neither
    a = np.array([1] * 7 + [0] * 1 + [1] * 12 + [0] * 5, bool)
    b = np.array([0] * 7 + [1] * 1 + [1] * 12 + [0] * 5, bool)
    t = mcnemar_exact(a, b)
    assert (t["a_only"], t["b_only"], t["n"]) == (7, 1, 25)
    assert t["p_value"] == pytest.approx(stats.binomtest(7, 8, 0.5).pvalue)
    assert t["p_value"] == pytest.approx(2 * (1 + 8) / 2 ** 8)  # 2 P(X ≤ 1), X ~ Bin(8, ½)
    assert mcnemar_exact(a, a)["p_value"] == 1.0


def test_holm_step_down_on_a_hand_example():
    # sorted 0.01, 0.02, 0.04, 0.30 → ×4, ×3, ×2, ×1 = 0.04, 0.06, 0.08, 0.30 (monotone)
    assert holm([0.04, 0.01, 0.30, 0.02]) == pytest.approx([0.08, 0.04, 0.30, 0.06])
    assert holm([0.5, None, 0.01]) == [0.5, None, 0.02]


def test_bootstrap_difference_and_bounds():
    d = bootstrap_difference(np.array([0.1, 0.2, 0.3, -0.1]), 0.2)
    assert d["difference"] == 0.2 and d["p_value"] == pytest.approx(2 * (1 + 1) / 5)
    assert bootstrap_difference(np.ones(1999), 1.0)["p_value"] == pytest.approx(2 / 2000)
    assert bootstrap_difference(np.array([np.nan]), None)["p_value"] is None
    # no event in 10 h: the 95 % upper bound −ln(0.05) / 10 h
    assert poisson_upper_bound(0, 10.0) == pytest.approx(-np.log(0.05) / 10.0)
    assert wilson_interval(5, 10) == pytest.approx([0.2366, 0.7634], abs=1e-4)
