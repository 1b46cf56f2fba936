"""Generalised likelihood ratio (GLR) test for jumps in a linear system observed through a
Kalman filter (Willsky & Jones, "A generalized likelihood ratio approach to the detection
and estimation of jumps in linear systems", IEEE Trans. Automatic Control 21(1), 1976).

The filter.  x̂⁻_k = Φ_k x̂_{k−1},  γ_k = z_k − H_k x̂⁻_k,  x̂_k = x̂⁻_k + K_k γ_k.  Without a
fault the innovations are white, γ_k ~ N(0, S_k).

A jump.  Let the state jump by ν f at step θ (f a known direction, ν an unknown size):
x_k ← x_k + ν f for the first time at k = θ, propagated by the dynamics afterwards (for a
random-constant bias state the jump is a step of that bias).  The filter is linear, so
x − x̂ = (the fault-free error) + ν e_k, with the response e of the filter's own gains:

    e⁻_θ = f,   e⁻_k = Φ_k e_{k−1} (k > θ),   G(k; θ) = H_k e⁻_k,   e_k = (I − K_k H_k) e⁻_k

and γ_k = γ⁰_k + G(k; θ) ν, γ⁰ the fault-free innovations.  The log-likelihood ratio of
"jump (ν, θ)" against "no jump" over the steps θ … k is maximised over ν at

    d(k; θ) = Σ_{j=θ}^{k} G_jᵀ S_j⁻¹ γ_j,   C(k; θ) = Σ_{j=θ}^{k} G_jᵀ S_j⁻¹ G_j,
    ν̂(k; θ) = d / C,   l(k; θ) = 2 log Λ = d² / C

and, for a fixed θ and no jump, d ~ N(0, C), so l(k; θ) ~ χ²₁.  With several candidate
directions f_1 … f_p (here one per sensor: the unit vector of its bias state) the test is
max_{θ, i} l_i(k; θ): the direction that maximises it isolates, its θ and ν̂ estimate the
onset and the size.  Every S_j⁻¹ is applied as two triangular solves with the Cholesky
factor L_j (S_j = L_j L_jᵀ): ḡ = L⁻¹ G, γ̄ = L⁻¹ γ, d = Σ ḡᵀ γ̄, C = Σ ḡᵀ ḡ; nothing is
inverted.

The onsets.  The candidate onsets are a grid of every ``onset_every`` steps inside a
sliding window of ``window_steps`` (W&J's finite window: a hypothesis older than the
window is dropped), so that M = ⌈window / onset_every⌉ hypotheses are alive at a time.
Per step this costs p·M·(s² + 2ms) multiply-adds for the responses (s states, m
observations) and p·M·m per trajectory for d.  The responses depend on Φ, H, K and S only,
so a bank whose filter has the same gains for every trajectory (the plain Kalman filter on
a shared nominal model: its P, K and S do not depend on the data) computes them once for
the whole batch (``G = 1`` below) and only d is per trajectory.

:class:`KalmanGains` gives such shared gains: the covariance recursion of the plain Kalman
filter of the 30-state joint model, in its scaled sum/difference basis
(:mod:`drinsgen.estimation.filter`), the same gains the ``kf`` variant's filter applies.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable, NamedTuple

import numpy as np
import torch

from ..model.nominal import NominalModel
from .filter import FilterSettings, StrongTrackingFilter


@dataclass
class GlrOutput:
    """The bank's answer for each step of a chunk (B trajectories, n steps).

    Attributes
    ----------
    statistic : (B, n) float64
        max over the live onsets θ and the directions i of l_i(k; θ) = d²/C (χ²₁ for one
        fixed θ and i without a jump).
    direction : (B, n) int64
        The direction i of the maximum (−1 where no hypothesis carries information yet).
    onset_step : (B, n) int64
        Its onset θ, a step index counted from the bank's first step (−1 as above).
    size : (B, n) float64
        Its maximum-likelihood size ν̂ = d/C, in the units of the state (f is a unit vector).
    """

    statistic: torch.Tensor
    direction: torch.Tensor
    onset_step: torch.Tensor
    size: torch.Tensor


def _with_group(x: torch.Tensor, ndim: int) -> torch.Tensor:
    """x with a leading gain-group axis (size 1 when the model is shared by the batch)."""
    return x.unsqueeze(0) if x.dim() == ndim - 1 else x


class JumpGlr:
    """A bank of GLR jump hypotheses over a sliding window of candidate onsets.

    Parameters
    ----------
    signatures : (s, p) float
        The p jump directions f_i as columns, in the filter's state coordinates.
    window_steps : int
        W, the oldest onset considered is the step W − 1 before the current one.
    onset_every : int, default 1
        Δ, a hypothesis starts at every step k with k % Δ == 0 (steps counted from the
        bank's first); M = ⌈W / Δ⌉ are alive at once.
    batch : int
        B, the trajectories.
    dtype, device : where the bank computes (float64 recommended).
    step : callable, default :func:`bank_reference`
        ``step(bank, phi, h, gain, s_chol, gamma) -> GlrOutput``, the bank's update of a
        chunk: :func:`bank_reference` (eager, any device, a model per trajectory allowed)
        or :func:`bank_compiled` (the CPU kernels, float64, a model shared by the batch).
    """

    def __init__(self, signatures: torch.Tensor, window_steps: int, batch: int,
                 onset_every: int = 1, dtype=torch.float64, device="cpu", step=None):
        if window_steps < 1 or onset_every < 1:
            raise ValueError(f"window_steps ({window_steps}) and onset_every ({onset_every}) "
                             "must be >= 1")
        self.f = torch.as_tensor(signatures, dtype=dtype, device=device)
        if self.f.dim() != 2:
            raise ValueError(f"signatures: shape {tuple(self.f.shape)}; allowed: (states, directions)")
        self.every = int(onset_every)
        self.n_slots = -(-int(window_steps) // self.every)
        self.batch, self.dtype, self.device = batch, dtype, torch.device(device)
        s, p = self.f.shape
        self.start = torch.full((self.n_slots,), -1, dtype=torch.long, device=self.device)
        self.d = torch.zeros(batch, self.n_slots, p, dtype=dtype, device=self.device)
        self.e = None  # (G, M, s, p) the responses e_k of the live slots
        self.c = None  # (G, M, p) their information C
        self.k = 0
        self.step = bank_reference if step is None else step

    def update(self, phi: torch.Tensor, h: torch.Tensor, gain: torch.Tensor,
               s_chol: torch.Tensor, gamma: torch.Tensor) -> GlrOutput:
        """Consume n filter steps.

        Parameters
        ----------
        phi : (G, n, s, s) or (n, s, s)
            Φ_k, the transition into step k (x̂⁻_k = Φ_k x̂_{k−1}).
        h : (G, n, m, s), (n, m, s) or (m, s)
            H_k.
        gain : (G, n, s, m) or (n, s, m)
            K_k, the filter's gain at step k.
        s_chol : (G, n, m, m) or (n, m, m)
            L_k, lower Cholesky factor of the innovation covariance S_k.
        gamma : (B, n, m)
            The innovations γ_k of the B trajectories.

        G is 1 (the model shared by the batch) or B (a model per trajectory).

        Returns
        -------
        GlrOutput, each field (B, n).
        """
        opts = dict(dtype=self.dtype, device=self.device)
        gamma = gamma.to(**opts)
        B, n, m = gamma.shape
        if B != self.batch:
            raise ValueError(f"gamma: {B} trajectories; the bank was made for {self.batch}")
        phi = _with_group(phi.to(**opts), 4)
        gain = _with_group(gain.to(**opts), 4)
        s_chol = _with_group(s_chol.to(**opts), 4)
        h = h.to(**opts)
        if h.dim() == 2:
            h = h.expand(n, -1, -1)
        h = _with_group(h, 4)
        groups = phi.shape[0]
        if groups not in (1, B) or any(a.shape[0] not in (1, groups) for a in (h, gain, s_chol)):
            raise ValueError(f"the model's leading axis must be 1 or B ({B}); got "
                             f"{[tuple(a.shape) for a in (phi, h, gain, s_chol)]}")
        s, p = self.f.shape
        if self.e is None:
            self.e = torch.zeros(groups, self.n_slots, s, p, **opts)
            self.c = torch.zeros(groups, self.n_slots, p, **opts)
        return self.step(self, phi, h, gain, s_chol, gamma)

    def maximum(self):
        """max over slots and directions of d²/C, with its direction, onset and ν̂ (B,)."""
        zero = torch.zeros((), dtype=self.dtype, device=self.device)
        informed = self.c > torch.finfo(self.dtype).tiny  # (G, M, p): a hypothesis without
        # information (C = 0: its response has not reached the observation) scores 0
        info = torch.where(informed, self.c, torch.ones((), dtype=self.dtype, device=self.device))
        weight = torch.where(informed, info.reciprocal(), zero)  # 1/C, a scalar per hypothesis
        best, where = (self.d * self.d * weight).flatten(1).max(1)
        p = self.f.shape[1]
        slot, direction = where // p, where % p
        group = torch.arange(self.batch, device=self.device) if self.c.shape[0] > 1 else 0
        size = self.d.flatten(1).gather(1, where.unsqueeze(1)).squeeze(1) * weight[group, slot, direction]
        any_informed = informed.flatten(1).any(1).expand(self.batch)
        minus = torch.full_like(direction, -1)
        return (best, torch.where(any_informed, direction, minus),
                torch.where(any_informed, self.start[slot], minus), size)


def bank_reference(bank: JumpGlr, phi, h, gain, s_chol, gamma) -> GlrOutput:
    """The bank's update of one chunk, step by step in PyTorch (the specification of
    :func:`bank_compiled`).

    Parameters
    ----------
    bank : JumpGlr
        The bank, its state (e, C, d, the slots' onsets, the step count) updated in place.
    phi, h, gain, s_chol : (G, n, s, s), (G, n, m, s), (G, n, s, m), (G, n, m, m)
        Φ_k, H_k, K_k and L_k with their gain-group axis (G = 1 or B).
    gamma : (B, n, m)
        The innovations.

    Returns
    -------
    GlrOutput, each field (B, n).
    """
    opts = dict(dtype=bank.dtype, device=bank.device)
    B, n, m = gamma.shape
    groups = phi.shape[0]
    # γ̄ = L⁻¹ γ for the whole chunk at once
    gbar = torch.linalg.solve_triangular(s_chol, gamma.unsqueeze(-1), upper=False).squeeze(-1)
    out_l = torch.empty(B, n, **opts)
    out_i = torch.empty(B, n, dtype=torch.long, device=bank.device)
    out_t = torch.empty(B, n, dtype=torch.long, device=bank.device)
    out_v = torch.empty(B, n, **opts)
    pick = lambda a, j: a[:, j] if a.shape[0] == groups else a[:, j].expand(groups, *a.shape[2:])  # noqa: E731
    for j in range(n):
        # e⁻_k = Φ_k e_{k−1} for every live hypothesis; a new one starts at e⁻_θ = f
        e_pred = pick(phi, j).unsqueeze(1) @ bank.e
        if bank.k % bank.every == 0:
            slot = (bank.k // bank.every) % bank.n_slots
            e_pred[:, slot] = bank.f
            bank.c[:, slot] = 0.0
            bank.d[:, slot] = 0.0
            bank.start[slot] = bank.k
        # G(k; θ) = H_k e⁻_k, whitened: ḡ = L_k⁻¹ G
        g = pick(h, j).unsqueeze(1) @ e_pred
        L = pick(s_chol, j)
        g_bar = torch.linalg.solve_triangular(L.unsqueeze(1), g, upper=False)
        # d += ḡᵀ γ̄,  C += ḡᵀ ḡ
        if groups == 1:  # one (B, m) × (m, M p) product
            bank.d += (gbar[:, j] @ g_bar[0].transpose(0, 1).reshape(m, -1)).view_as(bank.d)
        else:
            bank.d += torch.einsum("bm,bkmp->bkp", gbar[:, j], g_bar)
        bank.c += (g_bar * g_bar).sum(-2)
        # e_k = e⁻_k − K_k G(k; θ)
        bank.e = e_pred - pick(gain, j).unsqueeze(1) @ g
        bank.k += 1
        out_l[:, j], out_i[:, j], out_t[:, j], out_v[:, j] = bank.maximum()
    return GlrOutput(out_l, out_i, out_t, out_v)


def _as_kernel_input(x: torch.Tensor) -> np.ndarray:
    """x as the kernels take it: a C-contiguous numpy array on the CPU (a view where it
    already is one)."""
    return np.ascontiguousarray(x.cpu().numpy())


def bank_compiled(bank: JumpGlr, phi, h, gain, s_chol, gamma) -> GlrOutput:
    """:func:`bank_reference` by the CPU kernels of :mod:`drinsgen.kernels.glr`: the slots'
    responses once for the batch, then each trajectory's sums and maximum, the slots and
    the trajectories in parallel.  For a model shared by the batch (G = 1) in float64 on
    the CPU; the same numbers to rounding.

    Parameters
    ----------
    bank, phi, h, gain, s_chol, gamma :
        As :func:`bank_reference`.

    Returns
    -------
    GlrOutput, each field (B, n).
    """
    from ..kernels import glr as kernels
    if phi.shape[0] != 1 or bank.dtype != torch.float64 or bank.device.type != "cpu":
        raise ValueError("the compiled GLR bank needs one model for the batch (G = 1), float64, "
                         "on the CPU; use bank_reference otherwise")
    B, n, m = gamma.shape
    p = bank.f.shape[1]
    phi_n, h_n, gain_n, chol_n = (_as_kernel_input(x[0].expand(n, *x.shape[-2:]))
                                  for x in (phi, h, gain, s_chol))
    if not (h_n == h_n[:1]).all():  # H may vary along the chunk in the reference; not here
        raise ValueError("the compiled GLR bank needs one H for the chunk")
    h_n = h_n[0]
    M = bank.n_slots
    # the slots side by side: e (s, M·p), C (M·p,), d (B, M·p), slot-major
    e = _as_kernel_input(bank.e[0].permute(1, 0, 2).reshape(bank.f.shape[0], M * p))
    c = _as_kernel_input(bank.c[0].reshape(M * p))
    d = _as_kernel_input(bank.d.reshape(B, M * p))
    start = bank.start.numpy().copy()
    gbar, weight, informed = np.empty((n, m, M * p)), np.empty((n, M * p)), np.empty(n, np.bool_)
    kernels.responses(phi_n, h_n, gain_n, chol_n, _as_kernel_input(bank.f), bank.k, bank.every,
                      float(torch.finfo(torch.float64).tiny), e, c, gbar, weight, informed)
    stat, size = np.empty((B, n)), np.empty((B, n))
    direction, onset = np.empty((B, n), np.int64), np.empty((B, n), np.int64)
    kernels.sums(gbar, weight, informed, chol_n, _as_kernel_input(gamma), bank.k, bank.every, p, start, d,
                 stat, direction, onset, size)
    # the state after the chunk: the slots started in it, e, C and d
    for k in range(-(-bank.k // bank.every) * bank.every, bank.k + n, bank.every):
        bank.start[(k // bank.every) % M] = k
    bank.e = torch.from_numpy(e).reshape(-1, M, p).permute(1, 0, 2).contiguous().unsqueeze(0)
    bank.c = torch.from_numpy(c).reshape(1, M, p)
    bank.d = torch.from_numpy(d).reshape(B, M, p)
    bank.k += n
    return GlrOutput(*(torch.from_numpy(x) for x in (stat, direction, onset, size)))


def gains_reference(phi, P, q, h, r, ceiling):
    """The plain Kalman filter's covariance recursion over a chunk, step by step in PyTorch
    (the specification of :func:`gains_compiled`).

    P⁻ = Φ P Φᵀ + Q,  S = H P⁻ Hᵀ + R = L Lᵀ,  K = P⁻ Hᵀ S⁻¹ (Cholesky solves),
    P = P⁻ − K H P⁻, then the variance ceiling (by congruence) and the symmetrisation.

    Parameters
    ----------
    phi : (n, s, s) float64
        Φ_k in the filter's basis.
    P : (s, s) float64
        P before the chunk.
    q, h : (s, s), (m, s) float64
        Q and H.
    r : (m, m) float64
        R.
    ceiling : (s,) float64
        The variance ceiling.

    Returns
    -------
    gain : (n, s, m), s_chol : (n, m, m), P : (s, s), all float64.
    """
    n = phi.shape[0]
    gains = torch.empty(n, phi.shape[1], h.shape[0], dtype=torch.float64, device=phi.device)
    chol = torch.empty(n, h.shape[0], h.shape[0], dtype=torch.float64, device=phi.device)
    for j in range(n):
        P_pred = phi[j] @ P @ phi[j].T + q
        pht = P_pred @ h.T
        L, info = torch.linalg.cholesky_ex(h @ pht + r)
        if int(info):
            raise FloatingPointError("innovation covariance S lost positive definiteness")
        K = torch.cholesky_solve(pht.T, L).T
        P = P_pred - K @ pht.T
        diag = torch.diagonal(P)
        if bool((diag > ceiling).any()):  # the filter's ceiling, by congruence
            c = torch.sqrt(torch.clamp(ceiling / diag, max=1.0))
            P = P * c.unsqueeze(-1) * c.unsqueeze(-2)
        P = 0.5 * (P + P.T)
        gains[j], chol[j] = K, L
    return gains, chol, P


def gains_compiled(phi, P, q, h, r, ceiling):
    """:func:`gains_reference` by the CPU kernel :func:`drinsgen.kernels.glr.kalman_gains`
    (Φ's zeros skipped; the same numbers to rounding).

    Parameters and returns as :func:`gains_reference`.
    """
    from ..kernels.glr import kalman_gains
    n, s, m = phi.shape[0], phi.shape[1], h.shape[0]
    gains, chol = np.empty((n, s, m)), np.empty((n, m, m))
    P_n = _as_kernel_input(P).copy()  # the kernel updates it in place
    lost = kalman_gains(_as_kernel_input(phi), P_n,
                        *(_as_kernel_input(x) for x in (q, h, torch.diagonal(r), ceiling)), gains, chol)
    if lost:
        raise FloatingPointError("innovation covariance S lost positive definiteness")
    return torch.from_numpy(gains), torch.from_numpy(chol), torch.from_numpy(P_n)


class GlrSteps(NamedTuple):
    """The GLR test's implementation: the gains' recursion and the bank's update."""

    gains: Callable
    bank: Callable


#: the eager references (any device) and the CPU kernels
REFERENCE = GlrSteps(gains_reference, bank_reference)
COMPILED = GlrSteps(gains_compiled, bank_compiled)


class KalmanGains:
    """The gains K_k and Cholesky factors L_k of the plain Kalman filter of the 30-state
    joint model, for a batch that shares one nominal model (so one P for every trajectory).

    P⁻ = Φ P Φᵀ + Q,  S = H P⁻ Hᵀ + R = L Lᵀ,  K = P⁻ Hᵀ S⁻¹ (Cholesky solves),
    P = P⁻ − K H P⁻, then the filter's variance ceiling and symmetrisation: the
    recursion of :meth:`~drinsgen.estimation.covariance_form.CovarianceForm.step` for ``variant='kf'`` in the
    covariance form, float64, in the filter's scaled sum/difference basis y = T D⁻¹ x, so
    that its K and S are those the ``kf`` filter applies to every trajectory (in float64
    equal to rounding; the float32 square-root form differs from them by its rounding).

    Parameters
    ----------
    settings : FilterSettings
        The run's filter settings (P₀ and the bias random-walk scale are read; the variant
        and form are replaced by ``kf`` and ``covariance``).
    nominal : NominalModel
        The navigation computer's model of the run (Φ, Q, R).
    step : callable, default :func:`gains_reference`
        The recursion over a chunk (:func:`gains_reference` or :func:`gains_compiled`).
    """

    def __init__(self, settings: FilterSettings, nominal: NominalModel, step=None):
        kf = StrongTrackingFilter(replace(settings, variant="kf", form="covariance"), nominal, 1,
                                  torch.float64, nominal.device)
        self.filter = kf
        self.h, self.r, self.q = kf.h, torch.diag(kf.r), kf.q_mat
        self.ceiling = kf.ceiling
        self.P = kf.P[0].clone()
        self.step = gains_reference if step is None else step

    def run(self, phi_si: torch.Tensor):
        """The gains of one chunk of n steps.

        Parameters
        ----------
        phi_si : (n, 30, 30) float64
            Φ_k in SI, joint-state order (the nominal model's chunk).

        Returns
        -------
        phi_y : (n, 30, 30) float64
            Φ_k in the scaled y basis.
        gain : (n, 30, 9) float64
            The Kalman gains K_k.
        s_chol : (n, 9, 9) float64
            L_k, the Cholesky factors of S_k = L_k L_kᵀ.
        """
        phi = self.filter.scaled_transition(phi_si, torch.float64)
        gains, chol, self.P = self.step(phi, self.P, self.q, self.h, self.r, self.ceiling)
        return phi, gains, chol


def bias_signatures(kf: StrongTrackingFilter) -> torch.Tensor:
    """(30, 12) the jump directions of the 12 sensors' biases in the filter's y basis, in the
    sensor order of :data:`drinsgen.model.sensors.SENSORS`: a unit step of the scaled bias
    state (0.001 °/h for a gyro, 1 µg for an accelerometer; :data:`filter.STATE_SCALE`).

    Parameters
    ----------
    kf : StrongTrackingFilter
        The filter whose y basis (``theta_index``, the 12 bias states' rows) is meant.

    Returns
    -------
    (30, 12) float64: column i the unit vector of sensor i's scaled bias state.
    """
    f = torch.zeros(30, 12, dtype=torch.float64)
    f[kf.theta_index.cpu(), torch.arange(12)] = 1.0
    return f


def chi2_threshold(false_alarm_per_h: float, dt_s: float, n_hypotheses: int) -> float:
    """The level h of max l that a no-jump run exceeds at most ``false_alarm_per_h`` times an
    hour: each l is χ²₁ for a fixed onset and direction, and by the union bound over the
    n_hypotheses tested per step and the 3600/dt_s steps of an hour,
    P(exceedance in an hour) ≤ (3600/dt_s) · n_hypotheses · P(χ²₁ > h).  Conservative: the
    hypotheses of one step, and consecutive steps, are strongly correlated.

    Parameters
    ----------
    false_alarm_per_h : float
        The allowed exceedances of a no-jump run per hour (> 0, < 3600 / dt_s).
    dt_s : float
        The interval between tests (s).
    n_hypotheses : int
        The hypotheses (onset × direction) tested per step.

    Returns
    -------
    float: h = F⁻¹_{χ²₁}(1 − α), α = false_alarm_per_h · dt_s / 3600 / n_hypotheses.
    """
    from scipy.special import chdtri  # scipy.stats.chi2.isf's function, without its 0.6 s import
    alpha = false_alarm_per_h * dt_s / 3600.0 / n_hypotheses
    if not 0 < alpha < 1:
        raise ValueError(f"false_alarm_per_h: {false_alarm_per_h}; allowed: > 0 and < 3600 / dt_s")
    return float(chdtri(1, alpha))


__all__ = ["GlrOutput", "JumpGlr", "KalmanGains", "GlrSteps", "REFERENCE", "COMPILED",
           "bank_reference", "bank_compiled", "gains_reference", "gains_compiled",
           "bias_signatures", "chi2_threshold"]
