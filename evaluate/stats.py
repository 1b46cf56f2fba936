"""The statistics every figure of the scorer is reported with: binomial and Poisson
confidence bounds, the exact McNemar test, Holm's step-down correction and the paired
bootstrap over runs.

The tests themselves are scipy's (:func:`scipy.stats.binomtest`, :func:`scipy.stats.chi2`);
what is written here is how they are applied to paired detectors on the same runs.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats as _st

#: the significance level of the leaderboard's paired comparisons (after Holm's correction)
ALPHA = 0.05
#: resamples of the paired bootstrap; its seed, so that a report is the same every time
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 20261222


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> list[float] | None:
    """Wilson score interval [lo, hi] of a binomial proportion ``successes / n`` (None when
    n = 0), scipy's: centre (p + z²/2n)/(1 + z²/n) ± z √(p(1−p)/n + z²/4n²)/(1 + z²/n)."""
    if n == 0:
        return None
    ci = _st.binomtest(int(successes), int(n)).proportion_ci(confidence, method="wilson")
    return [float(ci.low), float(ci.high)]


def poisson_upper_bound(k: int, hours: float, confidence: float = 0.95) -> float | None:
    """One-sided upper confidence bound of a Poisson rate (per hour) with ``k`` events in
    ``hours``: χ²_{confidence}(2k + 2) / (2 hours), the rate λ at which
    P(N ≤ k | λ·hours) = 1 − confidence (−ln 0.05 / hours ≈ 3.0 / hours for k = 0);
    None when ``hours`` is 0."""
    if not hours or hours <= 0:
        return None
    if k < 0:
        raise ValueError(f"k = {k}: a count of events is never negative")
    return float(_st.chi2.ppf(confidence, 2 * int(k) + 2) / (2.0 * hours))


def mcnemar_exact(a: np.ndarray, b: np.ndarray) -> dict:
    """Exact McNemar test of two paired binary outcomes (the same runs, two detectors).

    Only the discordant runs carry information: n₁₀ runs where ``a`` succeeds and ``b``
    fails, n₀₁ the reverse.  Under H₀ (equal success probabilities) n₁₀ ~ Bin(n₁₀ + n₀₁, ½),
    and the two-sided p-value is that of the exact binomial test (1 without discordant runs).

    Parameters
    ----------
    a, b : (N,) bool
        Per run, whether each detector succeeded (detected, diagnosed correctly).

    Returns
    -------
    dict: ``n``, ``a_only`` (n₁₀), ``b_only`` (n₀₁), ``p_value``.
    """
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    if a.shape != b.shape:
        raise ValueError(f"paired outcomes of shapes {a.shape} and {b.shape}: not the same runs")
    n10, n01 = int((a & ~b).sum()), int((~a & b).sum())
    p = 1.0 if n10 + n01 == 0 else float(_st.binomtest(n10, n10 + n01, 0.5).pvalue)
    return {"n": int(a.size), "a_only": n10, "b_only": n01, "p_value": p}


def holm(p_values) -> list[float]:
    """Holm's step-down adjusted p-values (Holm 1979), which control the family-wise error
    rate over the m tests: sorted ascending, p̃₍ᵢ₎ = max_{j ≤ i} min(1, (m − j + 1) p₍ⱼ₎).
    None entries (tests that could not be made) stay None and do not count in m."""
    idx = [i for i, p in enumerate(p_values) if p is not None]
    out: list[float | None] = [None] * len(p_values)
    m = len(idx)
    running = 0.0
    for rank, i in enumerate(sorted(idx, key=lambda i: p_values[i])):
        running = max(running, min(1.0, (m - rank) * p_values[i]))
        out[i] = running
    return out


def bootstrap_weights(n: int, resamples: int = BOOTSTRAP_RESAMPLES,
                      seed: int = BOOTSTRAP_SEED) -> np.ndarray:
    """(R, n) multiplicities of the nonparametric bootstrap over n units: each row is how
    often each unit is drawn in one resample of size n with replacement (multinomial with
    equal probabilities), the same rows for every detector so that differences are paired."""
    rng = np.random.default_rng(seed)
    return rng.multinomial(n, np.full(n, 1.0 / n), size=resamples).astype(np.float64) if n else \
        np.zeros((resamples, 0))


def bootstrap_difference(diff: np.ndarray, observed: float) -> dict:
    """Percentile interval and two-sided p-value of a paired difference from its bootstrap
    replicates.

    Parameters
    ----------
    diff : (R,) float
        The difference A − B recomputed on each resample (NaN where undefined).
    observed : float
        The difference on the runs themselves.

    Returns
    -------
    dict: ``difference``, ``ci95`` [2.5 %, 97.5 %], ``p_value`` = min(1, 2 (min(#(Δ* ≤ 0),
    #(Δ* ≥ 0)) + 1) / (R + 1)), from the resamples on either side of zero (the percentile
    test; at least 2 / (R + 1)).
    """
    d = np.asarray(diff, np.float64)
    d = d[np.isfinite(d)]
    if observed is None or not np.isfinite(observed) or not len(d):
        return {"difference": None, "ci95": None, "p_value": None}
    lo, hi = np.percentile(d, [2.5, 97.5])
    # the resamples on either side of zero, each count + 1 over R + 1 (Davison & Hinkley
    # 1997, eq. 4.11): never 0 from a finite number of resamples
    R = len(d)
    p = min(1.0, 2.0 * (min(int((d <= 0).sum()), int((d >= 0).sum())) + 1) / (R + 1))
    return {"difference": float(observed), "ci95": [float(lo), float(hi)], "p_value": p}


def power_binomial_difference(n: int, p: float, power: float = 0.8, alpha: float = ALPHA) -> float:
    """The smallest difference δ in a success rate near ``p`` that a two-sided test at level
    ``alpha`` detects with probability ``power`` from n paired runs, in the normal
    approximation with independent outcomes: δ = (z_{1−α/2} + z_{power}) √(2 p (1 − p) / n).
    (Paired detectors whose outcomes agree on most runs resolve smaller differences.)"""
    if n <= 0:
        return math.inf
    z = _st.norm.ppf(1 - alpha / 2) + _st.norm.ppf(power)
    return float(z * math.sqrt(2.0 * p * (1.0 - p) / n))


__all__ = ["ALPHA", "BOOTSTRAP_RESAMPLES", "BOOTSTRAP_SEED", "wilson_interval", "poisson_upper_bound",
           "mcnemar_exact", "holm", "bootstrap_weights", "bootstrap_difference",
           "power_binomial_difference"]
