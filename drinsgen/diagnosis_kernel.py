"""Compiled CPU kernel of the streaming modified-Bayes diagnosis (:class:`Diagnoser`).

The eager PyTorch update makes some forty passes over (B, 12, n) arrays per chunk (the
power-of-two window sums, the doubling minimum), each one through main memory.  This
kernel runs one trajectory at a time, all twelve sensors and the whole chunk, with its
rows in cache; trajectories run in parallel threads.

It computes exactly what the PyTorch update computes, in the same order: the window sums
use the same power-of-two partial sums (so the chunking still cannot change a bit), and
the window minimum (van Herk / Gil-Werman: block prefix and suffix minima, three
comparisons per sample) is exact in any order.  The only difference a test can see is
the last bit of ``log`` between libraries.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from . import lanes  # noqa: F401  (first: sets the vector width of the code generator)

N_SENSORS = 12
_FLAGS = dict(cache=True, error_model="numpy", boundscheck=False)


@njit(**_FLAGS)
def _sliding_sum_row(x, length, work, out):
    """out[j] = x[j] + … + x[j + length − 1] as :func:`drinsgen.diagnosis.sliding_sum`;
    work (levels, T) is scratch."""
    T = x.shape[0]
    for k in range(T):
        work[0, k] = x[k]
    span, b = 1, 0
    while 2 * span <= length:
        for k in range(span):
            work[b + 1, k] = work[b, k]
        for k in range(span, T):
            work[b + 1, k] = work[b, k] + work[b, k - span]
        span *= 2
        b += 1
    offset, first = 0, True
    n_out = T - length + 1
    for bb in range(b, -1, -1):
        if (length >> bb) & 1:
            start = length - 1 - offset
            if first:
                for j in range(n_out):
                    out[j] = work[bb, start + j]
                first = False
            else:
                for j in range(n_out):
                    out[j] = out[j] + work[bb, start + j]
            offset += 1 << bb


@njit(**_FLAGS)
def _sliding_min_row(y, w, prefix, suffix, out):
    """out[s] = min(y[s], …, y[s + w − 1]) for s = 0 … T − w (van Herk / Gil-Werman)."""
    T = y.shape[0]
    for k in range(T):
        prefix[k] = y[k] if k % w == 0 else min(prefix[k - 1], y[k])
    for k in range(T - 1, -1, -1):
        suffix[k] = y[k] if (k % w == w - 1 or k == T - 1) else min(suffix[k + 1], y[k])
    for s in range(T - w + 1):
        out[s] = min(suffix[s], prefix[s + w - 1])


@njit(parallel=True, **_FLAGS)
def diagnose_chunk(cat_u, hist_d, N, M, threshold, sigma0, n_seen, pre, t,
                   run, alarm_state, v_alarm, v_sensor, v_time, p_alarm, p_sensor, p_time,
                   n_alarms, n_alarms_pre, score_pre, score_post, d_out, dcat_out):
    """One chunk of n samples for B trajectories.

    cat_u (B, 12, N−1+n): the previous N−1 estimates, then the chunk; hist_d (B, 12, M):
    the previous M values of d; pre (B, n): t_k < onset; t (n,).  Writes d (B, 12, n) and
    the new d history source dcat (B, 12, M+n); updates the per-trajectory state in place
    (shapes as in :class:`drinsgen.diagnosis.Diagnoser`)."""
    B = cat_u.shape[0]
    n = d_out.shape[2]
    Tu = cat_u.shape[2]
    Td = M + n
    lev_u = 1
    while (1 << lev_u) <= N:
        lev_u += 1
    lev_d = 1
    while (1 << lev_d) <= M + 1:
        lev_d += 1
    for b in prange(B):
        work = np.empty((lev_u, Tu))
        sq = np.empty(Tu)
        s1 = np.empty(n)
        s2 = np.empty(n)
        workd = np.empty((lev_d, Td))
        wsum = np.empty((N_SENSORS, n))
        wmin = np.empty((N_SENSORS, n))
        prefix = np.empty(Td)
        suffix = np.empty(Td)
        runs = np.empty((N_SENSORS, n), np.int64)
        for i in range(N_SENSORS):
            x = cat_u[b, i]
            for k in range(Tu):
                sq[k] = x[k] * x[k]
            _sliding_sum_row(x, N, work, s1)
            _sliding_sum_row(sq, N, work, s2)
            s0 = sigma0[i] ** 2
            dc = dcat_out[b, i]
            for k in range(M):
                dc[k] = hist_d[b, i, k]
            r = run[b, i]
            for j in range(n):
                var_i = s2[j] / (N - 1)
                var_ii = (s2[j] - s1[j] * s1[j] / N) / (N - 1)
                if var_ii < 0.0:
                    var_ii = 0.0
                xr = (var_i + s0) / (var_ii + s0)
                d = xr - np.log(xr) - 1.0
                if n_seen + j + 1 < N:
                    d = 0.0
                d_out[b, i, j] = d
                dc[M + j] = d
                r = r + 1 if d > threshold[i] else 0
                runs[i, j] = r
            run[b, i] = r
            _sliding_sum_row(dc, M + 1, workd, wsum[i])
            _sliding_min_row(dc, M + 1, prefix, suffix, wmin[i])
            for j in range(n):
                if n_seen + j < M:  # windows reaching before the first sample
                    wmin[i, j] = 0.0
        state = alarm_state[b]
        for j in range(n):
            confirmed = False
            for i in range(N_SENSORS):
                if runs[i, j] >= M + 1:
                    confirmed = True
                w = wmin[i, j]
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
            if confirmed and not v_alarm[b]:
                v_alarm[b], v_sensor[b], v_time[b] = True, _argmax(wsum, j), t[j]
            if confirmed and not pre[b, j] and not p_alarm[b]:
                p_alarm[b], p_sensor[b], p_time[b] = True, _argmax(wsum, j), t[j]
        alarm_state[b] = state


@njit(**_FLAGS)
def _argmax(wsum, j):
    """First sensor with the largest confirmation-window sum at sample j."""
    best, arg = wsum[0, j], 0
    for i in range(1, wsum.shape[0]):
        if wsum[i, j] > best:
            best, arg = wsum[i, j], i
    return arg
