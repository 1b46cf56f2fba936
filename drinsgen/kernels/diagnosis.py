"""Compiled CPU kernel of the streaming modified-Bayes diagnosis (:class:`Diagnoser`).

The eager PyTorch update makes some forty passes over (B, 12, n) arrays per chunk (the
power-of-two window sums, the doubling minimum), each one through main memory.  This
kernel runs one trajectory at a time, all twelve sensors and the whole chunk, with its
rows in cache (it reads the estimates as the filter writes them, time first, and keeps
the histories itself); trajectories run in parallel threads.

It computes exactly what the PyTorch update computes, in the same order: the window sums
use the same power-of-two partial sums (so the chunking still cannot change a bit), and
the window minimum (van Herk / Gil-Werman: block prefix and suffix minima, three
comparisons per sample) is exact in any order.  The only difference a test can see is
the last bits of ``ln``: the kernel's is written out (:mod:`drinsgen.kernels.elementary`, so that
its loop vectorises), within 2 units in the last place of the library's.  The sums of d over the confirmation window,
which decide the isolated sensor, are formed only where an alarm is confirmed (once or
twice per trajectory), from the same partial sums in the same order.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import prange

from .compiler import helper, kernel  # first: the code generator's settings
from .elementary import ln

N_SENSORS = 12


@helper()
def _sliding_sum_row(x, length, work, out):
    """out[j] = x[j] + … + x[j + length − 1] as :func:`drinsgen.estimation.diagnosis.sliding_sum`;
    work (levels, T) is scratch.

    Every loop indexes from 0 into a view that starts at its offset: an index such as
    ``k − span`` could be negative for all the compiler knows, so Numba would wrap it
    around (a branch per access, which keeps the loop from being vectorised)."""
    T = x.shape[0]
    w0 = work[0]
    for k in range(T):
        w0[k] = x[k]
    span, b = 1, 0
    while 2 * span <= length:
        src, dst = work[b], work[b + 1]
        for k in range(span):
            dst[k] = src[k]
        src_late, dst_late = src[span:], dst[span:]
        for k in range(T - span):
            dst_late[k] = src_late[k] + src[k]
        span *= 2
        b += 1
    offset, first = 0, True
    n_out = T - length + 1
    for bb in range(b, -1, -1):
        if (length >> bb) & 1:
            part = work[bb][length - 1 - offset:]
            if first:
                for j in range(n_out):
                    out[j] = part[j]
                first = False
            else:
                for j in range(n_out):
                    out[j] = out[j] + part[j]
            offset += 1 << bb


@helper()
def _block_sum(x, level, p):
    """The level-``level`` partial sum of :func:`_sliding_sum_row` at p, alone:
    x[p − 2^level + 1] + … + x[p], added in the same order (so with the same bits)."""
    if level == 0:
        return x[p]
    return _block_sum(x, level - 1, p) + _block_sum(x, level - 1, p - (1 << (level - 1)))


@helper()
def _window_sum(x, length, j):
    """Entry j of :func:`_sliding_sum_row`, x[j] + … + x[j + length − 1], alone and with
    the same bits (the same partial sums, combined in the same order)."""
    b = 0
    while (2 << b) <= length:
        b += 1
    offset, total, first = 0, 0.0, True
    for bb in range(b, -1, -1):
        if (length >> bb) & 1:
            v = _block_sum(x, bb, length - 1 - offset + j)
            total = v if first else total + v
            first = False
            offset += 1 << bb
    return total


@helper()
def _sliding_min_row(y, w, prefix, suffix, out):
    """out[s] = min(y[s], …, y[s + w − 1]) for s = 0 … T − w (van Herk / Gil-Werman: the
    running minima from the start and from the end of each block of w samples)."""
    T = y.shape[0]
    for b0 in range(0, T, w):
        b1 = min(b0 + w, T)
        m = y[b0]
        prefix[b0] = m
        for k in range(b0 + 1, b1):
            m = min(m, y[k])
            prefix[k] = m
        m = y[b1 - 1]
        suffix[b1 - 1] = m
        for k in range(b1 - 2, b0 - 1, -1):
            m = min(m, y[k])
            suffix[k] = m
    late = prefix[w - 1:]
    for s in range(T - w + 1):
        out[s] = min(suffix[s], late[s])


@helper()
def _isolate(dcat, j, length):
    """The first sensor with the largest sum of d over the ``length`` samples of the
    confirmation window that ends at chunk sample j (dcat (12, M + n): M samples of history,
    then the chunk).  Needed once or twice per trajectory, so the sums are formed here, not
    for every sample."""
    best, arg = _window_sum(dcat[0], length, j), 0
    for i in range(1, dcat.shape[0]):
        v = _window_sum(dcat[i], length, j)
        if v > best:
            best, arg = v, i
    return arg


class BayesTest(NamedTuple):
    """The test's settings: window ``N`` and confirmation ``M`` (samples), the thresholds
    (12,) and the estimates' a-priori σ₀ (12,), in the test's units (deg/h, µg)."""

    N: int
    M: int
    threshold: np.ndarray
    sigma0: np.ndarray


class DiagnosisState(NamedTuple):
    """Per trajectory, carried from chunk to chunk and updated in place (shapes as in
    :class:`drinsgen.estimation.diagnosis.Diagnoser`): the previous N−1 estimates ``hist_u``
    (B, 12, N−1) and M values of d ``hist_d`` (B, 12, M), the run lengths above threshold
    ``run`` (B, 12), the alarm state, the first verdict (``v_*``) and the first verdict
    after the onset (``p_*``), the alarm counts and the ROC scores before and after the
    onset (B, 12)."""

    hist_u: np.ndarray
    hist_d: np.ndarray
    run: np.ndarray
    alarm_state: np.ndarray
    v_alarm: np.ndarray
    v_sensor: np.ndarray
    v_time: np.ndarray
    p_alarm: np.ndarray
    p_sensor: np.ndarray
    p_time: np.ndarray
    n_alarms: np.ndarray
    n_alarms_pre: np.ndarray
    score_pre: np.ndarray
    score_post: np.ndarray


@kernel(parallel=True, nogil=True)
def _diagnose_chunk(theta, unit, hist_u, hist_d, N, M, threshold, sigma0, n_seen, pre, t,
                   run, alarm_state, v_alarm, v_sensor, v_time, p_alarm, p_sensor, p_time,
                   n_alarms, n_alarms_pre, score_pre, score_post, d_out, stat_out):
    """One chunk of n samples for B trajectories.

    theta (B, n, 12): the estimates, θ̂ / unit in the test's units (deg/h, µg); hist_u
    (B, 12, N−1) and hist_d (B, 12, M): the previous N−1 estimates and M values of d, both
    advanced in place; pre (B, n): t_k < onset; t (n,).  Writes d (B, n, 12) and the
    confirmation statistic max_i W_k(i) / h_i (B, n) (W: the minimum of d over the
    confirmation window; an alarm is confirmed iff it exceeds 1); updates the
    per-trajectory state in place (shapes as in :class:`drinsgen.estimation.diagnosis.Diagnoser`)."""
    B, n = theta.shape[0], theta.shape[1]
    Tu = N - 1 + n
    Td = M + n
    lev_u = 1
    while (1 << lev_u) <= N:
        lev_u += 1
    for b in prange(B):
        x = np.empty(Tu)  # one sensor's estimates: its history, then the chunk
        work = np.empty((lev_u, Tu))
        sq = np.empty(Tu)
        s1 = np.empty(n)
        s2 = np.empty(n)
        d_row = np.empty(n)
        dcat = np.empty((N_SENSORS, Td))  # every sensor's d: its history, then the chunk
        wmin = np.empty((N_SENSORS, n))
        prefix = np.empty(Td)
        suffix = np.empty(Td)
        runs = np.empty((N_SENSORS, n), np.int64)
        for i in range(N_SENSORS):
            hu = hist_u[b, i]
            for k in range(N - 1):
                x[k] = hu[k]
            late = x[N - 1:]
            for j in range(n):
                late[j] = theta[b, j, i] / unit[i]
            tail = x[n:]
            for k in range(N - 1):
                hu[k] = tail[k]
            for k in range(Tu):
                sq[k] = x[k] * x[k]
            _sliding_sum_row(x, N, work, s1)
            _sliding_sum_row(sq, N, work, s2)
            s0 = sigma0[i] ** 2
            dc = dcat[i]
            hd = hist_d[b, i]
            for k in range(M):
                dc[k] = hd[k]
            # d of eq. 24 in a loop of its own, which vectorises (the written-out ln);
            # the run lengths below do not
            for j in range(n):
                var_i = s2[j] / (N - 1)
                var_ii = (s2[j] - s1[j] * s1[j] / N) / (N - 1)
                if var_ii < 0.0:
                    var_ii = 0.0
                xr = (var_i + s0) / (var_ii + s0)
                dj = xr - ln(xr) - 1.0
                d_row[j] = dj if n_seen + j + 1 >= N else 0.0
            r = run[b, i]
            for j in range(n):
                d = d_row[j]
                d_out[b, j, i] = d
                dc[M + j] = d
                r = r + 1 if d > threshold[i] else 0
                runs[i, j] = r
            run[b, i] = r
            dtail = dc[n:]
            for k in range(M):
                hd[k] = dtail[k]
            _sliding_min_row(dc, M + 1, prefix, suffix, wmin[i])
            for j in range(n):
                if n_seen + j < M:  # windows reaching before the first sample
                    wmin[i, j] = 0.0
        state = alarm_state[b]
        for j in range(n):
            confirmed = False
            top = 0.0
            for i in range(N_SENSORS):
                if runs[i, j] >= M + 1:
                    confirmed = True
                w = wmin[i, j]
                if w / threshold[i] > top:
                    top = w / threshold[i]
                if pre[b, j]:
                    if w > score_pre[b, i]:
                        score_pre[b, i] = w
                elif w > score_post[b, i]:
                    score_post[b, i] = w
            if confirmed and not state:
                n_alarms[b] += 1
                if pre[b, j]:
                    n_alarms_pre[b] += 1
            state = confirmed
            stat_out[b, j] = top
            if confirmed and not v_alarm[b]:
                v_alarm[b], v_sensor[b], v_time[b] = True, _isolate(dcat, j, M + 1), t[j]
            if confirmed and not pre[b, j] and not p_alarm[b]:
                p_alarm[b], p_sensor[b], p_time[b] = True, _isolate(dcat, j, M + 1), t[j]
        alarm_state[b] = state


def diagnose_chunk(theta, unit, test: BayesTest, carried: DiagnosisState, n_seen: int, pre, t,
                   d_out, stat_out):
    """One chunk of n samples for B trajectories.

    Parameters
    ----------
    theta : (B, n, 12) the estimates; θ̂ / unit is in the test's units (deg/h, µg)
    unit : (12,) the SI value of each sensor's unit (:data:`drinsgen.model.units.SENSOR_UNIT_SI`)
    test : :class:`BayesTest`; carried : :class:`DiagnosisState`, updated in place
    n_seen : samples before this chunk; pre : (B, n) t_k < onset; t : (n,) times (s)
    d_out : (B, n, 12) written: the diagnosis function d.
    stat_out : (B, n) written: the confirmation statistic max_i W_k(i) / h_i.

    The named tuples are unpacked here, in Python (Numba's parallel loops lost writes through
    tuples)."""
    c = carried
    _diagnose_chunk(theta, unit, c.hist_u, c.hist_d, test.N, test.M, test.threshold,
                    test.sigma0, n_seen, pre, t, c.run, c.alarm_state, c.v_alarm, c.v_sensor,
                    c.v_time, c.p_alarm, c.p_sensor, c.p_time, c.n_alarms, c.n_alarms_pre,
                    c.score_pre, c.score_post, d_out, stat_out)


__all__ = ["BayesTest", "DiagnosisState", "diagnose_chunk"]
