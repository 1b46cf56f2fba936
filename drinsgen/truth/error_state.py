"""Error-state truth of two DRINS on one ship, chunk by chunk.

:class:`TruthSimulator` owns everything the filter must never see: the per-trajectory IMU
errors and faults, the true error states and the noise.  It propagates the joint 30-state
error model with the nominal model's transition matrices
(:class:`drinsgen.model.nominal.NominalModel`) and returns the true states and the
observations z_k = H x_k + v_k (:func:`drinsgen.model.observation.observe`).
Memory is O(B·n) whatever the duration.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ..model.batched import matvec
from ..model.error_model import joint_state, per_system
from ..model.faults import FaultLabels, FaultScenario, draw_labels, fault_bias
from ..model.nominal import NominalChunk, NominalModel
from ..model.observation import MINUS_OR_ZERO, N_OBS, PLUS, observe
from ..model.scenario import Scenario
from ..model.streams import DATASET, generator
from .noise import NoiseStreams
from .unmodelled import UnmodelledErrors, any_unmodelled

# noise channels drawn per step, in this order
_N_GM, _N_WHITE = 12, 12
N_NOISE_CHANNELS = _N_GM + _N_WHITE + N_OBS


class TruthSimulator:
    """True error states and observations for trajectories ``indices`` (global indices).

    The truth is always propagated in float64 (it is cheap); the filter may run in float32.

    Parameters
    ----------
    scenario : Scenario
        The scenario (IMU errors, initial errors, observation noise, faults, seed).
    indices : sequence of int
        The B trajectories' global indices: each draws its IMU errors, initial navigation
        errors and noise from its own streams.
    namespace : int
        The random namespace (:data:`~drinsgen.model.streams.DATASET` or the
        calibration's); labels drawn outside the dataset's namespace are fault-free.
    device : str or torch.device
        Where the tensors live.
    labels : FaultLabels, optional
        The B trajectories' fault labels; drawn from the fault design when None.
    steps : TruthSteps
        The implementation of each stage (keyword only).
    """

    def __init__(self, scenario: Scenario, indices, namespace: int = DATASET, device="cpu",
                 labels: FaultLabels | None = None, *, steps):
        self.s = scenario
        #: the implementation of each stage (:class:`~drinsgen.truth.steps.TruthSteps`)
        self.steps = steps
        self.indices = list(indices)
        self.device = torch.device(device)
        B = len(self.indices)
        f64 = dict(dtype=torch.float64, device=self.device)
        faults = scenario.faults if namespace == DATASET else FaultScenario()
        self.labels = labels if labels is not None else draw_labels(
            faults, scenario.seed, self.indices, scenario.dt_s)
        residual, gm0, nav0 = np.empty((B, 12)), np.empty((B, 12)), np.empty((B, 2, 9))
        sig0 = scenario.initial.sigma_si(math.radians(scenario.motion.latitude_deg))
        for b, i in enumerate(self.indices):
            residual[b], gm0[b] = scenario.imu.draw_initial(generator(scenario.seed, i, "imu", namespace))
            nav0[b] = sig0 * generator(scenario.seed, i, "initial", namespace).standard_normal((2, 9))
        self.residual = torch.from_numpy(residual).to(**f64)
        self.gm = torch.from_numpy(gm0).to(**f64)
        self.nav = torch.from_numpy(nav0).to(**f64)
        self.bias = self.residual + self.gm + fault_bias(self.labels, torch.zeros(1, **f64))[:, 0]
        self.gm_a, self.gm_q = (torch.from_numpy(v).to(**f64)
                                for v in scenario.imu.gauss_markov_coefficients(scenario.dt_s))
        self.white = torch.from_numpy(scenario.imu.white_density_si * math.sqrt(scenario.dt_s)).to(**f64)
        self.obs_sigma = NominalModel(scenario).obs_sigma_si.to(**f64)
        self.noise = NoiseStreams(scenario.seed, self.indices, namespace)
        #: the error sources and fault kinds outside the paper's model (None: none)
        self.unmodelled = (UnmodelledErrors(scenario, self.indices, self.labels, namespace,
                                            steps=steps)
                           if any_unmodelled(scenario, self.labels) else None)

    def step_chunk(self, nominal: NominalChunk, keep_truth: bool = True):
        """Propagate over one chunk of n steps.

        Parameters
        ----------
        nominal : NominalChunk
            The chunk's Φ_k (n, 30, 30) and times t_s (n,) (s).
        keep_truth : bool
            False when the caller needs z only: the compiled kernel then does not write
            x_true (72 MB a chunk at B = 1000) and None is returned for it.

        Returns
        -------
        x_true : (B, n, 30) float64 or None
            The true joint error state at t_{k0+1} … t_{k0+n}, SI.
        z : (B, n, 9) float64
            The observations as the navigation computer gets them, SI.
        """
        x_true, z = self.steps.propagate(self, nominal, keep_truth)
        return x_true, self.observed(z, nominal.t_s)

    def extra_errors(self, t_s: torch.Tensor) -> torch.Tensor | float:
        """The unmodelled sensor errors over the steps ending at ``t_s``, or 0.

        Parameters
        ----------
        t_s : (n,) float64
            The steps' end times (s); each error is that of the step [t − dt, t].

        Returns
        -------
        (B, n, 12) float64 in SI (rad/s, m/s²), or 0.0 without unmodelled sources.
        """
        if self.unmodelled is None:
            return 0.0
        return torch.from_numpy(self.unmodelled.sensor_errors(t_s.cpu() - self.s.dt_s)).to(self.device)

    def observed(self, z: torch.Tensor, t_s: torch.Tensor) -> torch.Tensor:
        """z as the navigation computer gets it (:meth:`UnmodelledErrors.observe`).

        Parameters
        ----------
        z : (B, n, 9) float64
            The modelled observations H x + v (SI).
        t_s : (n,) float64
            Their times (s).

        Returns
        -------
        (B, n, 9) float64: ``z`` itself without unmodelled sources.
        """
        if self.unmodelled is None:
            return z
        return torch.from_numpy(self.unmodelled.observe(z.cpu().numpy(), t_s.cpu())).to(z.device)

    def sensor_errors(self, t_s: torch.Tensor, noise: torch.Tensor):
        """The sensors' errors over one chunk from its standard-normal draws.  Advances the
        instability state g_{k+1} = a g_k + q w_k (first-order Gauss-Markov).

        Parameters
        ----------
        t_s : (n,) float64
            The steps' end times t_{k+1} (s), for the fault biases.
        noise : (B, n, 33) float64
            Standard normals per step: 12 for the instability, 12 for the white noise,
            9 for the observation noise, in that order.

        Returns
        -------
        bias_seq : (B, n, 12) float64
            The biases at t_{k+1}: residual + Gauss-Markov instability + fault (SI).
        bias_prev : (B, n, 12) float64
            The biases over each step k (those at t_k).
        white : (B, n, 12) float64
            The white-noise increments over each step (rad, m/s).
        obs_noise : (B, n, 9) float64
            The observation noise v_k (SI).
        """
        B, n = noise.shape[0], noise.shape[1]
        gm_noise = noise[..., :_N_GM] * self.gm_q
        white = noise[..., _N_GM:_N_GM + _N_WHITE] * self.white
        obs_noise = noise[..., _N_GM + _N_WHITE:] * self.obs_sigma
        gm_seq = torch.empty(B, n, 12, dtype=torch.float64, device=noise.device)
        g = self.gm
        for j in range(n):
            g = self.gm_a * g + gm_noise[:, j]
            gm_seq[:, j] = g
        self.gm = g
        bias_seq = self.residual.unsqueeze(1) + gm_seq + fault_bias(self.labels, t_s)
        bias_prev = torch.cat([self.bias.unsqueeze(1), bias_seq[:, :-1]], 1)  # bias over step k
        return bias_seq, bias_prev, white, obs_noise



def propagate_reference(sim: TruthSimulator, nominal: NominalChunk, keep_truth: bool = True):
    """One chunk of :meth:`TruthSimulator.step_chunk` in eager PyTorch: the specification of
    :func:`propagate_compiled` (the same bits but for the normals' ln, cos and sin,
    :func:`~drinsgen.model.streams.standard_normals_reference`).

    x_{k+1} = A_k x_k + B_k b_k + w_k per system (A common to both), z = H x + v.

    Parameters
    ----------
    sim : TruthSimulator
        The simulator, whose state (navigation errors, biases, noise streams) advances.
    nominal : NominalChunk
        The chunk's Φ_k (n, 30, 30) and times t_s (n,).
    keep_truth : bool
        Unused: the eager path always forms x_true.

    Returns
    -------
    x_true : (B, n, 30) float64
    z : (B, n, 9) float64, before the unmodelled observation errors.
    """
    B, n = len(sim.indices), nominal.t_s.shape[0]
    noise = torch.from_numpy(sim.noise.next(n, N_NOISE_CHANNELS, sim.steps.normals)).to(sim.device)
    bias_seq, bias_prev, white, obs_noise = sim.sensor_errors(nominal.t_s, noise)
    bias_prev = bias_prev + sim.extra_errors(nominal.t_s)

    phi = nominal.phi
    phi_s = torch.stack([phi[:, :15, :15], phi[:, 15:, 15:]], 1)  # (n, 2, 15, 15)
    phi_aa = phi_s[:, 0, :9, :9]  # A is common to both systems
    phi_ab = phi_s[:, :, :9, 9:]  # (n, 2, 9, 6)
    bias_sys = per_system(bias_prev)  # (B, n, 2, 6)
    w = torch.nn.functional.pad(per_system(white), (0, 3))  # gyro white → φ, accel → δv
    nav_seq = torch.empty(B, n, 2, 9, dtype=torch.float64, device=sim.device)
    x = sim.nav
    for j in range(n):
        x = matvec(phi_aa[j], x) + matvec(phi_ab[j], bias_sys[:, j]) + w[:, j]
        nav_seq[:, j] = x
    sim.nav, sim.bias = x, bias_seq[:, -1]
    x_true = joint_state(nav_seq, per_system(bias_seq))
    z = observe(x_true, obs_noise)
    return x_true, z


def propagate_compiled(sim: TruthSimulator, nominal: NominalChunk, keep_truth: bool = True):
    """One chunk of :meth:`TruthSimulator.step_chunk` in one call of
    :func:`drinsgen.kernels.truth.truth_chunk`, which draws the normals itself (those the
    noise streams would give next) and forms the fault biases, as
    :class:`drinsgen.truth.noise.NoiseStreams` and :func:`drinsgen.model.faults.fault_bias`
    do.

    Parameters
    ----------
    sim : TruthSimulator
        The simulator, whose state (navigation errors, biases, noise streams) advances in
        place.
    nominal : NominalChunk
        The chunk's Φ_k (n, 30, 30) and times t_s (n,).
    keep_truth : bool
        False: x_true is not written (the kernel skips it) and None is returned for it.

    Returns
    -------
    x_true : (B, n, 30) float64 or None
    z : (B, n, 9) float64, before the unmodelled observation errors.
    """
    from ..kernels import truth as kernel
    first_normal = sim.noise.take(nominal.t_s.shape[0], N_NOISE_CHANNELS)
    B, n = len(sim.indices), nominal.t_s.shape[0]
    phi = nominal.phi
    phi_aa = phi[:, :9, :9].contiguous()
    phi_ab = torch.stack([phi[:, :9, 9:15], phi[:, 15:24, 24:30]], 1).contiguous()
    lab = sim.labels
    out = kernel.TruthOutputs(keep_truth, np.empty((B, n if keep_truth else 0, 30)),
                              np.empty((B, n, N_OBS)))
    errors = kernel.SensorErrors(sim.noise.keys, sim.gm_a.numpy(), sim.gm_q.numpy(),
                                 sim.white.numpy(), sim.obs_sigma.numpy(),
                                 sim.residual.numpy(), np.array(PLUS, np.int64),
                                 np.array(MINUS_OR_ZERO, np.int64))
    code = lab.kind_code
    bias_change = (code >= 0) & (code < len(kernel.FAULT_KINDS))
    extra = (sim.unmodelled.sensor_errors(nominal.t_s.cpu() - sim.s.dt_s)
             if sim.unmodelled is not None else np.empty((B, 0, 12)))
    faults = kernel.Faults(np.where(bias_change, lab.sensor, -1).astype(np.int64),
                           np.nan_to_num(np.asarray(lab.onset_s, dtype=np.float64), nan=np.inf),
                           np.ascontiguousarray(lab.magnitude_si, dtype=np.float64),
                           np.where(bias_change, code, 0).astype(np.int64),
                           float(lab.ramp_s), np.ascontiguousarray(extra))
    # the state tensors share their memory with these arrays: advanced in place
    state = kernel.TruthState(sim.gm.numpy(), sim.bias.numpy(), sim.nav.numpy())
    kernel.truth_chunk(errors, faults, first_normal,
                       nominal.t_s.to(torch.float64).contiguous().numpy(), phi_aa.numpy(),
                       phi_ab.numpy(), state, out)
    return (torch.from_numpy(out.x) if keep_truth else None), torch.from_numpy(out.z)


__all__ = ["N_NOISE_CHANNELS", "TruthSimulator", "propagate_reference", "propagate_compiled"]
