"""Compiled CPU kernel of the truth propagation over one chunk (:class:`TruthSimulator`).

Per trajectory and step k (t_k → t_{k+1}), with the standard-normal draws n_k::

    g_{k+1} = a ⊙ g_k + q ⊙ n_k^GM                         (Gauss-Markov instability)
    b_{k+1} = b_residual + g_{k+1} + f(t_{k+1})             (bias: residual, instability, fault)
    x_{k+1} = A_k x_k + G_k^s (b_k + e_k) + [σ_g n_k^g; σ_a n_k^a; 0]   per system s
    z_{k+1} = x_{k+1}[plus] − x_{k+1}[minus] + σ_z ⊙ n_k^z   (observation)

with the fault f of :func:`drinsgen.model.faults.fault_bias` (D on the faulty sensor from the
onset on, or D·clip((t − onset)/ramp_s, 0, 1) for a ramp; 0 on the other sensors) and
e_k the unmodelled sensor errors over step k (:mod:`drinsgen.truth.unmodelled`; none when
the array has no steps, and then the arithmetic is that of the kernel before it).

Eagerly this is a dozen small PyTorch calls per step over the batch.  Here tiles of
:data:`~drinsgen.kernels.lanes.LANES` trajectories run the whole chunk with the lane vectors of
:mod:`drinsgen.kernels.lanes` (the step's arithmetic on 16 trajectories per SIMD instruction), and
the tiles run in parallel threads.  Every lane executes the same arithmetic in the same
order (that of the one-trajectory-per-thread kernel it replaced: the same bits), so a
trajectory's numbers depend neither on its lane nor on the batch.  The PyTorch loop in
:meth:`TruthSimulator.step_chunk` (``backend="torch"``) is the reference it is tested
against.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import prange

from . import lanes
from .compiler import helper, kernel  # first: the code generator's settings
from .lanes import LANES
from .noise import fill_normals

N_GM, N_WHITE = 12, 12  # noise channels: GM (sensor order), white (sensor order), then z
FAULT_KINDS = {"step": 0, "ramp": 1}
#: steps of noise a tile draws at once (16 lanes × 32 steps × 33 normals: 135 kB, in cache)
NOISE_BLOCK_STEPS = 32


class SensorErrors(NamedTuple):
    """What stays fixed over a run, per batch (SI): the noise streams' key words
    ``noise_keys`` (B, 4) uint32 (:mod:`drinsgen.kernels.noise`), the Gauss-Markov
    coefficients ``gm_a`` and driving σ ``gm_q`` (12,), the white-noise σ per step
    ``white_sd`` (12,), the observation noise σ ``obs_sd`` (m,), the residual biases
    ``residual`` (B, 12), and the observation's joint-state indices ``plus``, ``minus`` (m,)
    (minus = 30: none)."""

    noise_keys: np.ndarray
    gm_a: np.ndarray
    gm_q: np.ndarray
    white_sd: np.ndarray
    obs_sd: np.ndarray
    residual: np.ndarray
    plus: np.ndarray
    minus: np.ndarray


class Faults(NamedTuple):
    """The batch's bias-change faults: ``sensor`` (B,) int64 (−1: none, or a fault of an
    unmodelled kind), ``onset_s`` (B,) (inf: none), ``magnitude`` (B,) SI, ``kind`` (B,)
    int64 (:data:`FAULT_KINDS`), ``ramp_s`` (the ramp's length), and the unmodelled sensor
    errors ``extra`` (B, n, 12) SI over each step, or (B, 0, 12) for none."""

    sensor: np.ndarray
    onset_s: np.ndarray
    magnitude: np.ndarray
    kind: np.ndarray
    ramp_s: float
    extra: np.ndarray


class TruthState(NamedTuple):
    """Carried from chunk to chunk, advanced in place: the instability ``gm`` (B, 12), the
    bias over the last step ``bias`` (B, 12), the navigation errors ``nav`` (B, 2, 9)."""

    gm: np.ndarray
    bias: np.ndarray
    nav: np.ndarray


class TruthOutputs(NamedTuple):
    """Written by the kernel: ``z`` (B, n, m) and, if ``keep_x``, ``x`` (B, n, 30)."""

    keep_x: bool
    x: np.ndarray
    z: np.ndarray


@helper()
def _truth_tile(rows, noise_rows, n_real, noise, gm_q, white_sd, obs_sd, gm_a, residual, fault_sensor,
                fault_onset, fault_magnitude, fault_kind, ramp_s, extra, t, phi_aa, phi_ab, plus,
                minus, gm, bias, nav, keep_x, x_out, z_out):
    """n steps of one tile: lanes l < n_real are trajectories rows[l], whose normals are
    noise[noise_rows[l]]; the other lanes repeat the last one and write nothing."""
    L = LANES
    n = noise.shape[1]
    m = z_out.shape[2]
    zero = 0.0
    g = np.empty((12, L))
    bprev = np.empty((12, L))
    bnew = np.empty((12, L))
    res = np.empty((12, L))
    fb = np.zeros((12, L))  # this step's fault bias, per sensor and lane
    x = np.empty((18, L))  # system s, state i at 9 s + i
    xt = np.empty((31, L))  # the joint truth, and a 0 for the observation rows without a minus
    bstep = np.empty((12, L))  # the bias over the step, with the unmodelled errors
    has_extra = extra.shape[1] > 0
    zs = np.empty((m, L))
    gm3 = gm.reshape((gm.shape[0], 12, 1))
    bias3 = bias.reshape((bias.shape[0], 12, 1))
    res3 = residual.reshape((residual.shape[0], 12, 1))
    nav3 = nav.reshape((nav.shape[0], 18, 1))
    for i in range(12):
        lanes.store1(g, i, lanes.load_rows(gm3, rows, i, 0))
        lanes.store1(bprev, i, lanes.load_rows(bias3, rows, i, 0))
        lanes.store1(res, i, lanes.load_rows(res3, rows, i, 0))
    for i in range(18):
        lanes.store1(x, i, lanes.load_rows(nav3, rows, i, 0))
    lanes.store1(xt, 30, lanes.splat(zero))
    for k in range(n):
        for l in range(L):
            sensor = fault_sensor[rows[l]]
            if sensor >= 0:
                since = t[k] - fault_onset[rows[l]]
                if fault_kind[rows[l]] == 1:
                    shape = since / ramp_s
                    shape = zero if shape < zero else (1.0 if shape > 1.0 else shape)
                else:
                    shape = 1.0 if since >= zero else zero
                fb[sensor, l] = fault_magnitude[rows[l]] * shape
        for i in range(12):
            gi = lanes.scaled_sum(gm_a[i], lanes.load1(g, i), gm_q[i], lanes.load_rows(noise, noise_rows, k, i))
            lanes.store1(g, i, gi)
            lanes.store1(bnew, i, lanes.add(lanes.add(lanes.load1(res, i), gi), lanes.load1(fb, i)))
        if has_extra:
            for i in range(12):
                lanes.store1(bstep, i, lanes.add(lanes.load1(bprev, i), lanes.load_rows(extra, rows, k, i)))
        else:
            for i in range(12):
                lanes.store1(bstep, i, lanes.load1(bprev, i))
        for s in range(2):
            for i in range(9):
                acc = lanes.splat(zero)
                for j in range(9):
                    acc = lanes.add_scaled(acc, phi_aa[k, i, j], lanes.load1(x, 9 * s + j))
                acc2 = lanes.splat(zero)
                for j in range(3):  # ε_s, then ∇_s (sensor order: g1 g2 a1 a2)
                    acc2 = lanes.add_scaled(acc2, phi_ab[k, s, i, j], lanes.load1(bstep, 3 * s + j))
                for j in range(3):
                    acc2 = lanes.add_scaled(acc2, phi_ab[k, s, i, 3 + j], lanes.load1(bstep, 6 + 3 * s + j))
                y = lanes.add(acc, acc2)
                if i < 6:  # gyro white noise → attitude, accelerometer white noise → velocity
                    c = 3 * s + i if i < 3 else 6 + 3 * s + i - 3  # its sensor
                    y = lanes.add(y, lanes.mul(lanes.load_rows(noise, noise_rows, k, N_GM + c), lanes.splat(white_sd[c])))
                else:  # the reference adds a zero
                    y = lanes.add(y, lanes.splat(zero))
                lanes.store1(xt, 15 * s + i, y)
            for i in range(9):
                lanes.store1(x, 9 * s + i, lanes.load1(xt, 15 * s + i))
            for j in range(3):
                lanes.store1(xt, 15 * s + 9 + j, lanes.load1(bnew, 3 * s + j))
                lanes.store1(xt, 15 * s + 12 + j, lanes.load1(bnew, 6 + 3 * s + j))
        for r in range(m):
            zr = lanes.add(lanes.sub(lanes.load1(xt, plus[r]), lanes.load1(xt, minus[r])),
                           lanes.mul(lanes.load_rows(noise, noise_rows, k, N_GM + N_WHITE + r), lanes.splat(obs_sd[r])))
            lanes.store1(zs, r, zr)
        for l in range(n_real):
            for r in range(m):
                z_out[rows[l], k, r] = zs[r, l]
        if keep_x:
            for l in range(n_real):
                for i in range(30):
                    x_out[rows[l], k, i] = xt[i, l]
        for i in range(12):
            lanes.store1(bprev, i, lanes.load1(bnew, i))
    for l in range(n_real):
        b = rows[l]
        for i in range(12):
            gm[b, i] = g[i, l]
            bias[b, i] = bprev[i, l]
        for i in range(18):
            nav[b, i // 9, i % 9] = x[i, l]


@kernel(parallel=True, nogil=True)
def _truth_chunk(noise_keys, first_normal, gm_q, white_sd, obs_sd, gm_a, residual, fault_sensor,
                fault_onset, fault_magnitude, fault_kind, ramp_s, extra, t, phi_aa, phi_ab, plus,
                minus, gm, bias, nav, keep_x, x_out, z_out):
    """noise_keys (B, 4) uint32, the trajectories' noise streams, whose normal number
    ``first_normal`` is the chunk's first (:mod:`drinsgen.kernels.noise`: step k's channel c
    is normal ``first_normal + 33 k + c``); gm_q, white_sd, gm_a (12,) and obs_sd (m,) in SI;
    residual (B, 12); the faults: sensor (B,) (−1 none), onset (B,) s, magnitude (B,) SI,
    kind (B,) (0 step, 1 ramp), ramp_s; extra (B, n, 12) or (B, 0, 12), the unmodelled
    sensor errors over each step (SI); t (n,) the times t_{k+1}; phi_aa (n, 9, 9); phi_ab
    (n, 2, 9, 6); plus, minus (m,) joint-state indices (minus = 30: none).  State gm, bias
    (B, 12) and nav (B, 2, 9) is advanced in place; writes z_out (B, n, m) and, if
    ``keep_x``, x_out (B, n, 30).

    A tile draws its noise :data:`NOISE_BLOCK_STEPS` steps at a time into a buffer that stays
    in cache, and propagates those steps (the state carried exactly between blocks: the
    same bits as one pass), so no (B, n, 33) array of normals is ever written."""
    B = noise_keys.shape[0]
    n = t.shape[0]
    L = LANES
    channels = N_GM + N_WHITE + z_out.shape[2]
    local = lanes.tile_rows(0, L)
    for tile in prange((B + L - 1) // L):
        rows = lanes.tile_rows(tile, B)
        n_real = min(L, B - tile * L)
        noise = np.empty((L, NOISE_BLOCK_STEPS, channels))
        flat = noise.reshape((L, NOISE_BLOCK_STEPS * channels))
        for k0 in range(0, n, NOISE_BLOCK_STEPS):
            k1 = min(n, k0 + NOISE_BLOCK_STEPS)
            first = first_normal + k0 * channels
            for l in range(L):
                key = noise_keys[rows[l]]
                fill_normals(np.uint64(key[0]), np.uint64(key[1]), np.uint64(key[2]),
                             np.uint64(key[3]), first, flat[l, :(k1 - k0) * channels])
            _truth_tile(rows, local, n_real, noise[:, :k1 - k0], gm_q, white_sd, obs_sd, gm_a,
                        residual, fault_sensor, fault_onset, fault_magnitude, fault_kind, ramp_s,
                        extra[:, k0:k1], t[k0:k1], phi_aa[k0:k1], phi_ab[k0:k1], plus, minus, gm, bias, nav,
                        keep_x, x_out[:, k0:k1], z_out[:, k0:k1])


def truth_chunk(errors: SensorErrors, faults: Faults, first_normal: int, t, phi_aa, phi_ab,
                state: TruthState, out: TruthOutputs):
    """One chunk of n steps for the whole batch.

    Parameters
    ----------
    errors : :class:`SensorErrors`; faults : :class:`Faults`
    first_normal : the number of the chunk's first normal in every trajectory's stream
        (step k's channel c is normal ``first_normal + 33 k + c``)
    t : (n,) the times t_{k+1} (s); phi_aa : (n, 9, 9) the navigation block A_k of Φ_k;
    phi_ab : (n, 2, 9, 6) the bias blocks of both systems
    state : :class:`TruthState`, advanced in place; out : :class:`TruthOutputs`, written

    The named tuples are unpacked here, in Python: Numba's parallel loops lost writes to
    arrays reached through a tuple (a test of a two-field tuple showed it), so the compiled
    function takes its arrays one by one."""
    _truth_chunk(errors.noise_keys, first_normal, errors.gm_q, errors.white_sd, errors.obs_sd,
                 errors.gm_a, errors.residual, faults.sensor, faults.onset_s, faults.magnitude,
                 faults.kind, faults.ramp_s, faults.extra, t, phi_aa, phi_ab, errors.plus, errors.minus,
                 state.gm, state.bias, state.nav, out.keep_x, out.x, out.z)


__all__ = ["FAULT_KINDS", "SensorErrors", "Faults", "TruthState", "TruthOutputs", "truth_chunk"]
