"""Error-state simulation of two DRINS on one ship, chunk by chunk.

Two parts, kept apart on purpose:

* :class:`NominalModel` is what the integrated navigation computer knows: the navigation
  output (here the nominal trajectory), the encoder angles and the calibrated mounting.
  From it come, per step, the transition matrices Φ_k (shared by every trajectory of the
  batch) that both the truth propagation and the filter use.
* :class:`TruthSimulator` owns everything the filter must never see: the per-trajectory
  IMU errors and faults, the true error states and the noise.  It returns the true states
  and the observations z_k = H x_k + v_k.

Time grid: step k spans [t_k, t_k+1) with t_k = k·dt.  A chunk of n steps starting at k0
yields samples at t_{k0+1} … t_{k0+n}: Φ_k maps the state at t_k to t_{k+1}, and z is
observed at t_{k+1}.  Memory is O(B·n) whatever the duration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from . import earth, error_model
from .batched import matvec
from .faults import FaultLabels, FaultScenario, draw_labels, fault_bias
from .imu import ImuGrade
from .observation import MINUS, N_OBS, PLUS, ObservationNoise
from .random import DATASET, NoiseStreams, generator
from .rotation import RotationScheme
from .rotation_math import axis_rotation
from .trajectory import ShipMotion
from .units import ARCSEC


@dataclass(frozen=True)
class InitialErrors:
    """1-σ navigation errors at the start of navigation (after the fine alignment)."""

    level_arcsec: float = 5.0
    heading_arcsec: float = 60.0
    velocity_mps: float = 0.001
    position_m: float = 1.0
    height_m: float = 0.1

    def sigma_si(self, latitude_rad: float) -> np.ndarray:
        """(9,) σ of [φ_E, φ_N, φ_U, δv_E, δv_N, δv_U, δL, δλ, δh] in SI."""
        r_m, r_n = earth.radii(torch.tensor(latitude_rad, dtype=torch.float64))
        lev, hdg = self.level_arcsec * ARCSEC, self.heading_arcsec * ARCSEC
        v = self.velocity_mps
        return np.array([lev, lev, hdg, v, v, v, self.position_m / float(r_m),
                         self.position_m / (float(r_n) * math.cos(latitude_rad)), self.height_m])


@dataclass(frozen=True)
class Scenario:
    """Everything that defines the simulated data (not how fast it is computed)."""

    duration_s: float = 72 * 3600.0
    dt_s: float = 1.0
    substeps: int = 4
    chunk_s: float = 300.0
    vertical_damping_period_s: float = 100.0
    motion: ShipMotion = field(default_factory=ShipMotion)
    rotation: RotationScheme = None
    offsets_s: tuple[float, float] = (0.0, 120.0)
    mounting_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: system 2's IMU centre relative to system 1's, body axes (m); only the strapdown
    #: fidelity sees it (the observation is lever-arm compensated, so the error model has none)
    lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    imu: ImuGrade = field(default_factory=ImuGrade)
    faults: FaultScenario = field(default_factory=FaultScenario)
    observation: ObservationNoise = field(default_factory=ObservationNoise)
    initial: InitialErrors = field(default_factory=InitialErrors)
    seed: int = 0
    fidelity: str = "error_state"  # or "strapdown" (drinsgen.strapdown_sim)
    imu_rate_hz: float = 100.0  # IMU sample rate of the strapdown fidelity

    @property
    def n_steps(self) -> int:
        return int(round(self.duration_s / self.dt_s))

    @property
    def chunk_steps(self) -> int:
        return max(1, int(round(self.chunk_s / self.dt_s)))


def mounting_matrix(angles_deg) -> torch.Tensor:
    """C_{s20}^b: system 2's base frame relative to system 1's (roll, pitch, yaw about x, y, z)."""
    r = [math.radians(a) for a in angles_deg]
    t = lambda a: torch.tensor(a, dtype=torch.float64)  # noqa: E731
    return axis_rotation(2, t(r[2])) @ axis_rotation(1, t(r[1])) @ axis_rotation(0, t(r[0]))


def system_mounting(scenario: Scenario, system: int) -> torch.Tensor:
    """C_{s0}^b of system ``system`` (0 or 1): the identity for system 1, whose base defines
    b, and the calibrated mounting (:func:`mounting_matrix`) for system 2."""
    return torch.eye(3, dtype=torch.float64) if system == 0 else mounting_matrix(scenario.mounting_deg)


@dataclass
class NominalChunk:
    """Shared, truth-free quantities for one chunk of n steps."""

    k0: int
    t_s: torch.Tensor  # (n,) sample times t_{k0+1} … t_{k0+n}
    phi: torch.Tensor  # (n, 30, 30) float64, Φ_k from t_k to t_{k+1}


class NominalModel:
    def __init__(self, scenario: Scenario, device="cpu"):
        self.s = scenario
        self.device = torch.device(device)
        self.mount = [system_mounting(scenario, k) for k in (0, 1)]

    def imu_to_nav(self, t_s: torch.Tensor, system: int, nav=None) -> torch.Tensor:
        """C_s^n(t) = C_b^n(t) C_{s0}^b C_s^{s0}(t - offset) for system 0 or 1, (…, 3, 3)."""
        if nav is None:
            nav = self.s.motion.sample(t_s)
        c_sb = self.s.rotation.imu_to_body(t_s - self.s.offsets_s[system])
        return nav["C_bn"] @ self.mount[system].to(t_s.device) @ c_sb

    def chunk(self, k0: int, n: int) -> NominalChunk:
        s, dev = self.s, self.device
        dt = s.dt_s
        k = torch.arange(k0, k0 + n, dtype=torch.float64, device=dev)
        t_start = k * dt
        # midpoint-rule sub-samples for the step mean of C_s^n
        frac = (torch.arange(s.substeps, dtype=torch.float64, device=dev) + 0.5) / s.substeps
        t_sub = (t_start.unsqueeze(1) + frac.unsqueeze(0) * dt).reshape(-1)
        nav_sub = s.motion.sample(t_sub)
        c_mean = [self.imu_to_nav(t_sub, a, nav_sub).reshape(n, s.substeps, 3, 3).mean(1)
                  for a in (0, 1)]
        nav_mid = s.motion.sample(t_start + 0.5 * dt)
        a = error_model.navigation_matrix(nav_mid, s.vertical_damping_period_s)
        phi = error_model.joint_transition(error_model.system_transition(a, c_mean[0], dt),
                                           error_model.system_transition(a, c_mean[1], dt))
        return NominalChunk(k0, t_start + dt, phi)

    def chunks(self, max_steps: int | None = None):
        """The chunks of the run, of ``chunk_steps`` steps (or ``max_steps`` if fewer)."""
        steps = self.s.chunk_steps if max_steps is None else max(1, min(self.s.chunk_steps, max_steps))
        k0 = 0
        while k0 < self.s.n_steps:
            n = min(steps, self.s.n_steps - k0)
            yield self.chunk(k0, n)
            k0 += n


# noise channels drawn per step, in this order
_N_GM, _N_WHITE = 12, 12
N_NOISE_CHANNELS = _N_GM + _N_WHITE + N_OBS


def _to_systems(per_sensor: torch.Tensor) -> torch.Tensor:
    """(…, 12) in sensor order [g1, g2, a1, a2] → (…, 2, 6) [system, (ε, ∇)]."""
    g1, g2, a1, a2 = per_sensor.split(3, -1)
    return torch.stack([torch.cat([g1, a1], -1), torch.cat([g2, a2], -1)], -2)


def _joint(nav: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """nav (…, 2, 9), bias (…, 2, 6) → joint 30-state (…, 30)."""
    return torch.cat([nav, bias], -1).flatten(-2)


class TruthSimulator:
    """True error states and observations for trajectories ``indices`` (global indices).

    The truth is always propagated in float64 (it is cheap); the filter may run in float32.
    """

    def __init__(self, scenario: Scenario, indices, namespace: int = DATASET, device="cpu",
                 labels: FaultLabels | None = None, implementation: str = "auto"):
        self.s = scenario
        if implementation == "auto":
            implementation = "compiled" if torch.device(device).type == "cpu" else "torch"
        if implementation not in ("compiled", "torch") or (
                implementation == "compiled" and torch.device(device).type != "cpu"):
            raise ValueError(f"truth implementation: {implementation!r}; allowed: auto, torch, "
                             "compiled (CPU only)")
        self.implementation = implementation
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
        self.obs_sigma = scenario.observation.sigma_si(math.radians(scenario.motion.latitude_deg)).to(**f64)
        self.noise = NoiseStreams(scenario.seed, self.indices, namespace)
        self.plus = torch.tensor(PLUS, device=self.device)
        self.minus = torch.tensor([m if m >= 0 else 30 for m in MINUS], device=self.device)

    def step_chunk(self, nominal: NominalChunk, keep_truth: bool = True):
        """Propagate over one chunk: returns ``(x_true (B, n, 30), z (B, n, 9))`` in SI.

        ``keep_truth=False`` says that the caller needs z only: the compiled kernel then
        does not write x_true (72 MB a chunk at B = 1000) and returns None for it."""
        B, n = len(self.indices), nominal.t_s.shape[0]
        if self.implementation == "compiled":  # the kernel draws its own normals
            return self._step_chunk_compiled(nominal, self.noise.take(n, N_NOISE_CHANNELS), keep_truth)
        noise = torch.from_numpy(self.noise.next(n, N_NOISE_CHANNELS)).to(self.device)
        bias_seq, bias_prev, white, obs_noise = self._sensor_errors(nominal.t_s, noise)

        phi = nominal.phi
        phi_s = torch.stack([phi[:, :15, :15], phi[:, 15:, 15:]], 1)  # (n, 2, 15, 15)
        phi_aa = phi_s[:, 0, :9, :9]  # A is common to both systems
        phi_ab = phi_s[:, :, :9, 9:]  # (n, 2, 9, 6)
        bias_sys = _to_systems(bias_prev)  # (B, n, 2, 6)
        w = torch.nn.functional.pad(_to_systems(white), (0, 3))  # gyro white → φ, accel → δv
        nav_seq = torch.empty(B, n, 2, 9, dtype=torch.float64, device=self.device)
        x = self.nav
        for j in range(n):
            x = matvec(phi_aa[j], x) + matvec(phi_ab[j], bias_sys[:, j]) + w[:, j]
            nav_seq[:, j] = x
        self.nav, self.bias = x, bias_seq[:, -1]
        x_true = _joint(nav_seq, _to_systems(bias_seq))
        padded = torch.nn.functional.pad(x_true, (0, 1))
        z = padded[..., self.plus] - padded[..., self.minus] + obs_noise
        return x_true, z

    def _sensor_errors(self, t_s: torch.Tensor, noise: torch.Tensor):
        """The sensors' errors over one chunk from its standard-normal draws (B, n, 33):
        the biases at t_{k+1} (residual + Gauss-Markov instability + fault) and over each
        step k (B, n, 12), the white-noise increments (B, n, 12) and the observation noise
        (B, n, 9), all SI.  Advances the instability state."""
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

    def _step_chunk_compiled(self, nominal: NominalChunk, first_normal: int, keep_truth: bool):
        """:meth:`step_chunk` in one call of :func:`drinsgen.simulator_kernel.truth_chunk`
        (which draws the normals from ``first_normal`` on, and forms the fault biases, as
        :class:`drinsgen.random.NoiseStreams` and :func:`drinsgen.faults.fault_bias` do)."""
        from .simulator_kernel import FAULT_KINDS, truth_chunk
        B, n = len(self.indices), nominal.t_s.shape[0]
        phi = nominal.phi
        phi_aa = phi[:, :9, :9].contiguous()
        phi_ab = torch.stack([phi[:, :9, 9:15], phi[:, 15:24, 24:30]], 1).contiguous()
        lab = self.labels
        x_true = torch.empty(B, n if keep_truth else 0, 30, dtype=torch.float64)
        z = torch.empty(B, n, N_OBS, dtype=torch.float64)
        truth_chunk(self.noise.keys, first_normal, self.gm_q.numpy(), self.white.numpy(),
                    self.obs_sigma.numpy(), self.gm_a.numpy(), self.residual.numpy(),
                    np.ascontiguousarray(lab.sensor, dtype=np.int64),
                    np.nan_to_num(np.asarray(lab.onset_s, dtype=np.float64), nan=np.inf),
                    np.ascontiguousarray(lab.magnitude_si, dtype=np.float64),
                    FAULT_KINDS[lab.kind], float(lab.ramp_s) if lab.kind == "ramp" else 1.0,
                    nominal.t_s.to(torch.float64).contiguous().numpy(), phi_aa.numpy(),
                    phi_ab.numpy(), self.plus.numpy(), self.minus.numpy(), self.gm.numpy(),
                    self.bias.numpy(), self.nav.numpy(), keep_truth, x_true.numpy(), z.numpy())
        return (x_true if keep_truth else None), z


def make_truth(scenario: Scenario, indices, namespace: int = DATASET, device="cpu",
               labels: FaultLabels | None = None):
    """The truth simulator of the scenario's fidelity (``error_state`` or ``strapdown``)."""
    if scenario.fidelity == "strapdown":
        from .strapdown_sim import StrapdownTruthSimulator
        return StrapdownTruthSimulator(scenario, indices, namespace, device, labels)
    return TruthSimulator(scenario, indices, namespace, device, labels)
