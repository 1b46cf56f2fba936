"""The truth's unmodelled errors: the error sources of :mod:`drinsgen.model.realism` and the
fault kinds the paper's model does not describe (:data:`~drinsgen.model.faults.UNMODELLED_KINDS`).

Both fidelities take them the same way, to first order:

* :meth:`UnmodelledErrors.sensor_errors` gives, per filter step k ([t_k, t_{k+1})), an
  added rate / specific force per sensor (B, n, 12), IMU axes, SI: the error-state truth adds
  it to the bias that drives the navigation errors over the step, the strapdown truth to
  the sensor errors of the step's IMU samples;
* :meth:`UnmodelledErrors.observe` adds the observation errors (gimbal, flexure) to z at
  t_{k+1} and then plays the navigation computer's data faults (outliers, held epochs).

Random numbers: per trajectory, constants from its ``"unmodelled"`` stream (always the
same number of draws in the same order, so switching one source on changes no other), the
per-step noise from the counter-based ``"unmodelled_noise"`` stream (7 channels: flexure ×3,
held epoch, outlier, outlier component, fault noise), the flicker noise from the
``"flicker"`` stream on its 10 s grid, and the on/off schedules of intermittent faults and
spikes from ``"fault_schedule"``.  Nothing depends on the batch or the chunk length.
Everything is float64 on the CPU; the per-step sums and the two recursions (the flicker's
components on its coarse grid, the wave flexure's second-order filter) run in
:mod:`drinsgen.kernels.unmodelled` (:func:`sensor_sums_compiled`, :func:`attitude_sums_compiled`,
:func:`flicker_steps_compiled`, :func:`flexure_filter_compiled`) or as the numpy code here
(:func:`sensor_sums_reference`, :func:`attitude_sums_reference`, :func:`flicker_steps_reference`,
:func:`flexure_filter_reference`: the references, the same bits), as the run's
:class:`~drinsgen.truth.steps.TruthSteps` say.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ..model import libm
from ..model import realism as rl
from ..model.attitude import axis_rotation
from ..model.batched import matmul, matvec
from ..model.faults import KINDS, FaultLabels
from ..model.nominal import NominalModel
from ..model.scenario import Scenario
from ..model.streams import DATASET, generator
from ..model.units import ARCSEC, DPH, UG
from .imu_samples import rates_and_forces
from .noise import NoiseStreams

PPM = 1e-6
#: channels of the per-step stream
FLEX, HOLD, OUTLIER, OUTLIER_WHICH, FAULT = 0, 3, 4, 5, 6
N_CHANNELS = 7
N_FLICKER = len(rl.FLICKER_TAUS_S)
_KIND = {k: i for i, k in enumerate(KINDS)}


def _per_sensor(gyro, acc):
    return np.array([gyro] * 6 + [acc] * 6, dtype=np.float64)


class UnmodelledErrors:
    """The unmodelled errors of trajectories ``indices`` (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        Its ``realism`` (the sources) and its faults' labels.
    indices : sequence of int
        Global trajectory indices.
    labels : FaultLabels
        The batch's faults (those of an unmodelled kind are applied here).
    namespace : int
        The random namespace (:mod:`drinsgen.model.streams`).
    steps : TruthSteps
        Whose ``sensor_sums`` and ``attitude_sums`` run the per-step sums.
    """

    def __init__(self, scenario: Scenario, indices, labels: FaultLabels, namespace: int = DATASET,
                 *, steps):
        # here, and in observe: scipy.special costs every command 0.17 s to import
        from scipy.special import ndtr
        self.s, src = scenario, scenario.realism
        #: the per-step sums' implementation (:class:`~drinsgen.truth.steps.TruthSteps`:
        #: the references below or :mod:`drinsgen.kernels.unmodelled`, the same bits)
        self.steps = steps
        self.src = src
        self.labels = labels
        self.indices = list(indices)
        self.namespace = namespace
        B = len(self.indices)
        self.nominal = NominalModel(scenario)
        draws = np.empty((B, 85))
        for b, i in enumerate(self.indices):
            draws[b] = generator(scenario.seed, i, "unmodelled", namespace).standard_normal(85)
        # columns: scale factor k (12), asymmetry a (12), misalignment (2 systems × gyro,
        # acc × 6 = 24), encoder biases (2 × 2), gimbal non-orthogonality (2 × 3), thermal (12),
        # flexure static (3), diurnal amplitude (3) and phase (3 normals → angle), the wave
        # flexure's two samples before the start (2 × 3)
        self.sf_k = draws[:, 0:12] * _per_sensor(src.gyro_scale_factor_ppm, src.acc_scale_factor_ppm) * PPM
        self.sf_a = draws[:, 12:24] * _per_sensor(src.gyro_scale_asymmetry_ppm, src.acc_scale_asymmetry_ppm) * PPM
        mis = draws[:, 24:48].reshape(B, 2, 2, 6)  # system, (gyro, acc), six angles
        mis = mis * np.array([src.gyro_misalignment_arcsec, src.acc_misalignment_arcsec])[None, None, :, None] * ARCSEC
        self.misalignment = rl.misalignment_matrix(torch.from_numpy(mis))  # (B, 2, 2, 3, 3)
        self.encoder_bias = draws[:, 48:52].reshape(B, 2, 2) * src.encoder_bias_arcsec * ARCSEC
        self.nonorth = draws[:, 52:58].reshape(B, 2, 3) * src.gimbal_nonorthogonality_arcsec * ARCSEC
        self.thermal = draws[:, 58:70] * _per_sensor(src.gyro_thermal_dph * DPH, src.acc_thermal_ug * UG)
        self.flex_static = draws[:, 70:73] * src.flexure_static_arcsec * ARCSEC
        self.flex_diurnal = draws[:, 73:76] * src.flexure_diurnal_arcsec * ARCSEC
        self.flex_phase = 2.0 * math.pi * ndtr(draws[:, 76:79])
        # each triad's E = diag(k) + N (the sources that are on), indexed by first sensor // 3
        self.triad_matrix = np.zeros((B, 4, 3, 3))
        for s in (0, 1):
            for j, first in enumerate((3 * s, 6 + 3 * s)):  # the gyro, then the accelerometer triad
                e = self.triad_matrix[:, first // 3]
                if src.on("misalignment"):
                    e += self.misalignment.numpy()[:, s, j]
                if src.on("scale_factor"):
                    e[:, [0, 1, 2], [0, 1, 2]] += self.sf_k[:, first:first + 3]
        self.noise = NoiseStreams(scenario.seed, self.indices, namespace, "unmodelled_noise")
        self.flicker_noise = NoiseStreams(scenario.seed, self.indices, namespace, "flicker")
        self.flicker_sigma = np.stack([rl.flicker_components(f) for f in
                                       _per_sensor(src.gyro_flicker_dph * DPH, src.acc_flicker_ug * UG)])
        self.flicker_a = libm.exp(-rl.FLICKER_STEP_S / np.asarray(rl.FLICKER_TAUS_S))
        #: (12, K) σ_c √(1 − a_c²): each component's drive per coarse interval
        self.flicker_drive = self.flicker_sigma * np.sqrt(1.0 - self.flicker_a ** 2)
        self.flicker_per_coarse = int(round(rl.FLICKER_STEP_S / scenario.dt_s))
        # stationary start, then the carried state: the last coarse sample's components
        self.flicker_state = (self.flicker_sigma[None] * self.flicker_noise.next(1, 12 * N_FLICKER)
                              .reshape(B, 12, N_FLICKER))
        self.flicker_last = 0  # index of the coarse interval whose value flicker_state holds
        a1, a2, c = rl.flexure_ar2(src.flexure_dynamic_arcsec * ARCSEC, src.flexure_period_s,
                                   src.flexure_damping, scenario.dt_s)
        self.flex_ar = (np.array([c]), np.array([1.0, -a1, -a2]))
        # (β_{−1}, β_{−2}) per axis from the process's stationary law: variance σ², lag-one
        # correlation ρ₁ = a₁ / (1 − a₂)
        sd, rho = src.flexure_dynamic_arcsec * ARCSEC, a1 / (1.0 - a2)
        n1, n2 = draws[:, 79:82], draws[:, 82:85]
        self.flex_start = sd * np.stack([n1, rho * n1 + math.sqrt(1.0 - rho * rho) * n2], -1)
        self.flex_zi = None  # lfilter's state, started stationary at the first chunk
        self.flex_last = None  # β_dyn at the previous sample (for β̇)
        self.last_z = None  # the last epoch the computer delivered
        self.rw = np.zeros(B)  # random-walk faults: the walk so far (SI)
        self._fault_setup()

    # ------------------------------------------------------------------ faults
    def _fault_setup(self):
        lab, sc = self.labels, self.s
        code = lab.kind_code
        self.fault_rows = np.nonzero(code >= _KIND["sf_step"])[0]
        self.schedule = {}
        for b in self.fault_rows:
            kind = KINDS[code[b]]
            if kind not in ("intermittent", "spikes"):
                continue
            rng = generator(sc.seed, self.indices[b], "fault_schedule", self.namespace)
            t, toggles = float(lab.onset_s[b]), []
            while t < sc.duration_s:
                if kind == "intermittent":
                    on = rng.exponential(lab.on_s)
                    toggles += [t, t + on]
                    t += on + rng.exponential(lab.off_s)
                else:
                    toggles += [t, t + lab.spike_s]
                    t += lab.spike_s + rng.exponential(max(lab.spike_interval_s - lab.spike_s, 1e-9))
            self.schedule[b] = np.asarray(toggles)

    def fault_active(self, b: int, t_s: np.ndarray) -> np.ndarray:
        """Whether run ``b``'s intermittent fault or spike is on at ``t_s``: an odd number of
        its schedule's toggles (on, off, on, …) lie at or before t.

        Parameters
        ----------
        b : int
            The run's row in the batch (one with an intermittent or spike fault).
        t_s : (n,) float64
            Times since the start of navigation (s).

        Returns
        -------
        (n,) bool
        """
        return np.searchsorted(self.schedule[b], t_s, side="right") % 2 == 1

    # ------------------------------------------------------------------ sensor errors
    def inputs(self, t_start_s: torch.Tensor):
        """Each system's true sensor inputs over the steps starting at ``t_start_s``: the
        step means of u and of |u| per sensor, ω_is^s (rad/s) then f^s (m/s²), in the sensor
        order, by the midpoint rule on ``scenario.substeps`` points (flips start and stop on
        whole seconds, so a step never holds a change of sign).

        Parameters
        ----------
        t_start_s : (n,) float64
            The steps' start times t_k (s).

        Returns
        -------
        u_mean : (n, 12) float64
            The mean of u over each step [t_k, t_k + dt].
        u_abs_mean : (n, 12) float64
            The mean of |u|.
        """
        sc, n, m = self.s, t_start_s.shape[0], self.s.substeps
        frac = (torch.arange(m, dtype=torch.float64) + 0.5) / m
        t = (t_start_s.unsqueeze(1) + frac.unsqueeze(0) * sc.dt_s).reshape(-1)
        u = torch.empty(n * m, 12, dtype=torch.float64)
        for s in (0, 1):
            w, f = rates_and_forces(sc.motion, sc.rotation, sc.offsets_s[s], self.nominal.mount[s], t)
            u[:, 3 * s:3 * s + 3], u[:, 6 + 3 * s:9 + 3 * s] = w, f
        u = u.view(n, m, 12)
        return u.mean(1), u.abs().mean(1)

    def sensor_errors(self, t_start_s: torch.Tensor) -> np.ndarray:
        """The added rate / specific force of every sensor over each step (see the module
        docstring): the sources (scale factor, misalignment, asymmetry, thermal transient,
        flicker) plus the unmodelled fault kinds.  Draws the chunk's per-step noise, which
        :meth:`observation_errors` and :meth:`observe` then use.

        Computed sensor by sensor on (B, n) planes with elementwise operations only (no
        matrix product, whose summation order a library may choose by shape), so a
        trajectory's numbers depend neither on the batch nor on the chunk.

        Parameters
        ----------
        t_start_s : (n,) float64
            The steps' start times t_k (s), consecutive.

        Returns
        -------
        (B, n, 12) float64: IMU axes, sensor order, rad/s and m/s².
        """
        src, sc = self.src, self.s
        B, n = len(self.indices), t_start_s.shape[0]
        need_inputs = src.on("scale_factor") or src.on("misalignment") or any(
            self.labels.kinds[b] == "sf_step" for b in self.fault_rows)
        u = u_abs = np.zeros((12, n))
        if need_inputs:
            u, u_abs = (np.ascontiguousarray(x.numpy().T) for x in self.inputs(t_start_s))  # (12, n)
        use_matrix = src.on("scale_factor") or src.on("misalignment")
        decay = libm.exp(-(t_start_s + 0.5 * sc.dt_s).numpy() / (src.thermal_time_constant_h * 3600.0))
        table, coarse = self._flicker(t_start_s) if src.on("flicker") else (np.zeros((B, 12, 1)), np.zeros(n, np.int64))
        out = np.empty((B, n, 12))
        self.steps.sensor_sums(use_matrix, self.triad_matrix, u, src.on("scale_factor"), self.sf_a,
                               u_abs, src.on("thermal"), self.thermal, decay, src.on("flicker"),
                               np.ascontiguousarray(table), coarse, out)
        planes = out.transpose(0, 2, 1)  # a view: the faults are added on it
        noise = self.noise.next(n, N_CHANNELS)
        self._step_noise = noise
        self._fault_errors(t_start_s.numpy(), noise[..., FAULT], u, planes)
        return np.ascontiguousarray(planes.transpose(0, 2, 1))

    def _flicker(self, t_start_s: torch.Tensor):
        """The flicker bias over the steps: (B, 12, M) the sum of the Gauss-Markov components
        per coarse interval touched, and (n,) each step's interval in it."""
        B = len(self.indices)
        k = np.rint(t_start_s.numpy() / self.s.dt_s).astype(np.int64)
        coarse = k // self.flicker_per_coarse
        last, old = int(coarse[-1]), self.flicker_last
        m = max(last - old, 0)
        w = (self.flicker_noise.next(m, 12 * N_FLICKER).reshape(B, m, 12, N_FLICKER) if m
             else np.empty((B, 0, 12, N_FLICKER)))
        table = np.empty((B, 12, m + 1))  # per coarse interval old … last
        self.steps.flicker(self.flicker_a, self.flicker_drive, w, self.flicker_state, table)
        self.flicker_last = max(last, old)
        return table, coarse - old

    def _fault_errors(self, t_start: np.ndarray, fault_noise: np.ndarray, u, out: np.ndarray):
        """Add the unmodelled fault kinds' errors to ``out`` (B, 12, n) (a view may do); ``u``
        (12, n) the inputs."""
        lab, sc = self.labels, self.s
        if not len(self.fault_rows):
            return
        white = sc.imu.white_density_si / math.sqrt(sc.dt_s)  # rate-equivalent σ per step
        for b in self.fault_rows:
            kind, i = lab.kinds[b], int(lab.sensor[b])
            d = float(lab.magnitude_si[b])
            on = t_start >= lab.onset_s[b]
            if not on.any():
                continue
            if kind == "sf_step":
                out[b, i] += on * d * PPM * u[i]
            elif kind == "noise":
                out[b, i] += on * math.sqrt(max(d * d - 1.0, 0.0)) * white[i] * fault_noise[b]
            elif kind in ("intermittent", "spikes"):
                out[b, i] += d * self.fault_active(b, t_start)
            elif kind == "random_walk":
                steps = on * (d / math.sqrt(3600.0)) * math.sqrt(sc.dt_s) * fault_noise[b]
                walk = self.rw[b] + np.cumsum(steps) - steps  # the walk at each step's start
                self.rw[b] = walk[-1] + steps[-1]
                out[b, i] += walk

    # ------------------------------------------------------------------ observation
    def observation_errors(self, t_s: torch.Tensor) -> np.ndarray:
        """What the gimbal and flexure sources add to z at the sample times: in the attitude
        rows z_att = C_b^n (g_1 − g_2 + β), and with a lever arm C_b^n (β̇ × r) in the
        velocity rows.  Needs this chunk's :meth:`sensor_errors` first (its noise drives
        the flexure).  Elementwise on (B, n) planes, like :meth:`sensor_errors`.

        Parameters
        ----------
        t_s : (n,) float64
            The sample times t_{k+1} (s).

        Returns
        -------
        (B, n, 9) float64: SI (rad, m/s; zero in the rows no source reaches).
        """
        src, sc = self.src, self.s
        B, n = len(self.indices), t_s.shape[0]
        out = np.zeros((B, n, 9))
        if not (src.on("gimbal") or src.on("flexure")):
            return out
        c_bn = sc.motion.sample(t_s)["c_bn"].numpy()  # (n, 3, 3)
        res = src.encoder_resolution_arcsec * ARCSEC
        angles = np.empty((2, 2, n))
        m_uo, m_ui, r_o = np.zeros((2, 3, n)), np.zeros((2, 3, n)), np.zeros((2, n, 3, 3))
        if src.on("gimbal"):
            for s in (0, 1):
                alpha, beta = sc.rotation.encoder_angles(t_s - sc.offsets_s[s])
                angles[s, 0], angles[s, 1] = alpha.numpy(), beta.numpy()
                # g = e_α u_o + e_β R_o(α) u_i − R_o(α) ν (gimbal_attitude_error), turned by
                # the mounting M: the directions of its three terms are shared by the batch
                one, zero = torch.ones(n, dtype=torch.float64), torch.zeros(n, dtype=torch.float64)
                none = torch.zeros(n, 3, dtype=torch.float64)
                mount = self.nominal.mount[s]
                for dest, (ea, eb) in ((m_uo, (one, zero)), (m_ui, (zero, one))):
                    d = rl.gimbal_attitude_error(alpha, beta, ea, eb, none, sc.rotation.outer_axis,
                                                 sc.rotation.inner_axis)
                    dest[s] = matvec(mount, d).numpy().T
                r_o[s] = matmul(mount, axis_rotation(sc.rotation.outer_axis, alpha)).numpy()
        beta = beta_dot = None
        if src.on("flexure"):
            beta, beta_dot = self._flexure(t_s.numpy(), self._step_noise[..., FLEX:FLEX + 3])
        # each system's ship attitude carries φ = C_b^n g; system 2's base turned by β adds
        # −C_b^n β to its φ: z_att = φ_1 − φ_2 = C_b^n (g_1 − g_2 + β)
        self.steps.attitude_sums(src.on("gimbal"), angles, self.encoder_bias, res, m_uo, m_ui, r_o,
                                 self.nonorth, beta is not None,
                                 beta if beta is not None else np.zeros((B, 3, 1)), c_bn, out)
        lever = np.asarray(sc.lever_arm_m, dtype=np.float64)
        if beta_dot is not None and lever.any():
            # system 2's lever arm turns with its base: C_b^n (β̇ × r)
            cross = np.stack([beta_dot[:, 1] * lever[2] - beta_dot[:, 2] * lever[1],
                              beta_dot[:, 2] * lever[0] - beta_dot[:, 0] * lever[2],
                              beta_dot[:, 0] * lever[1] - beta_dot[:, 1] * lever[0]], 1)
            for r in range(2):
                plane = out[:, :, 3 + r]
                for c in range(3):
                    plane += c_bn[None, :, r, c] * cross[:, c]
        return out

    def _flexure(self, t_s: np.ndarray, drive: np.ndarray):
        """β^b (B, 3, n) at ``t_s`` and its rate: static + diurnal + the AR(2) wave flexure
        driven by ``drive`` (B, n, 3) standard normals."""
        dt = self.s.dt_s
        b, a = self.flex_ar
        x = np.ascontiguousarray(drive.transpose(0, 2, 1))  # (B, 3, n)
        if self.flex_zi is None:  # lfilter's state for a stationary start (see __init__)
            a1, a2 = -a[1], -a[2]
            y1, y2 = self.flex_start[..., 0], self.flex_start[..., 1]  # β_{−1}, β_{−2}
            self.flex_zi = np.stack([a1 * y1 + a2 * y2, a2 * y1], -1)
        dyn, self.flex_zi = self.steps.flexure(b, a, x, self.flex_zi)
        last = self.flex_start[..., 0] if self.flex_last is None else self.flex_last
        prev = np.concatenate([last[:, :, None], dyn[:, :, :-1]], 2) if any(self.s.lever_arm_m) else None
        self.flex_last = dyn[:, :, -1].copy()
        # A sin(ωt + φ) = (A cos φ) sin ωt + (A sin φ) cos ωt: the sines of the batch's times only
        w = 2.0 * math.pi / rl.DIURNAL_PERIOD_S
        sin_t, cos_t = np.sin(w * t_s), np.cos(w * t_s)
        a_sin = (self.flex_diurnal * np.cos(self.flex_phase))[:, :, None]
        a_cos = (self.flex_diurnal * np.sin(self.flex_phase))[:, :, None]
        beta_dot = None
        if prev is not None:  # only the lever arm's velocity needs the rate
            beta_dot = (a_sin * cos_t - a_cos * sin_t) * w + (dyn - prev) / dt
        dyn += self.flex_static[:, :, None]
        dyn += a_sin * sin_t
        dyn += a_cos * cos_t
        return dyn, beta_dot

    def observe(self, z: np.ndarray, t_s: torch.Tensor) -> np.ndarray:
        """z as the navigation computer gets it: plus the observation errors, then its data
        faults (an outlier replaces one component by itself ± ``outlier_sigma`` σ; a lost
        epoch is delivered as the last one, held).  Needs this chunk's
        :meth:`sensor_errors` first.

        Parameters
        ----------
        z : (B, n, 9) float64
            The modelled observations H x + v at ``t_s`` (SI); not changed.
        t_s : (n,) float64
            Their times t_{k+1} (s).

        Returns
        -------
        (B, n, 9) float64: a new array.
        """
        from scipy.special import ndtr, ndtri
        src = self.src
        z = z + self.observation_errors(t_s)
        if src.on("data"):
            noise = self._step_noise
            sigma = self.nominal.obs_sigma_si.numpy()
            if src.outlier_probability > 0:
                b, k = np.nonzero(noise[..., OUTLIER] > ndtri(1.0 - src.outlier_probability))
                # which component, and the sign, from one more normal: 18 equally likely cases
                which = np.minimum((ndtr(noise[b, k, OUTLIER_WHICH]) * 18).astype(np.int64), 17)
                comp, sign = which // 2, np.where(which % 2 == 0, 1.0, -1.0)
                z[b, k, comp] += sign * src.outlier_sigma * sigma[comp]
            if src.repeat_probability > 0:
                held = noise[..., HOLD] > ndtri(1.0 - src.repeat_probability)
                rows = np.nonzero(held.any(1))[0]
                if len(rows):
                    n = z.shape[1]
                    idx = np.where(held[rows], -1, np.arange(n)[None, :])
                    idx = np.maximum.accumulate(idx, axis=1)  # the last delivered epoch (−1: before)
                    prev = self.last_z[rows] if self.last_z is not None else z[rows, 0]
                    padded = np.concatenate([prev[:, None], z[rows]], 1)
                    z[rows] = np.take_along_axis(padded, (idx + 1)[..., None], 1)
            self.last_z = z[:, -1].copy()
        return z


def any_unmodelled(scenario: Scenario, labels: FaultLabels) -> bool:
    """Whether the batch has any unmodelled source on or an unmodelled fault.

    Parameters
    ----------
    scenario : Scenario
        Its ``realism.sources``.
    labels : FaultLabels
        The batch's faults (their ``kind_code``).
    """
    return bool(scenario.realism.sources) or bool((labels.kind_code >= _KIND["sf_step"]).any())


def sensor_sums_reference(use_matrix, e, u, use_asym, sf_a, u_abs, use_thermal, thermal, decay,
                          use_flicker, table, coarse, out):
    """The per-step sums of the sensor sources, on (B, n) planes with elementwise operations
    only: the reference of :func:`drinsgen.kernels.unmodelled.sensor_errors`, with its
    arguments.

    Parameters
    ----------
    use_matrix : bool
        Scale factor or misalignment on: δu = E u per triad.
    e : (B, 4, 3, 3)
        E, per trajectory and triad.
    u, u_abs : (12, n)
        The sensors' inputs and their magnitudes (SI).
    use_asym : bool
        The asymmetric scale factor on.
    sf_a : (B, 12)
        The asymmetric scale factor, × |u|.
    use_thermal : bool
        The warm-up transient on.
    thermal : (B, 12)
        The warm-up transient's size (SI).
    decay : (n,)
        Its decay exp(−t / τ) at each step's middle.
    use_flicker : bool
        The flicker bias on.
    table : (B, 12, M)
        The flicker bias per coarse interval (SI).
    coarse : (n,) int64
        Each step's interval in ``table``.
    out : (B, n, 12) float64
        Written: the sum per step and sensor (SI).
    """
    B, n = out.shape[0], out.shape[1]
    planes = np.zeros((B, 12, n))  # sensor planes; transposed once at the end
    if use_matrix:
        # δu = E u per triad: each row a sum of three products, in order
        for i in range(12):
            t, r = divmod(i, 3)
            row = planes[:, i]
            for c in range(3):
                row += e[:, t, r, c, None] * u[None, 3 * t + c]
    if use_asym:
        planes += sf_a[:, :, None] * u_abs[None]
    if use_thermal:
        planes += thermal[:, :, None] * decay[None, None, :]
    if use_flicker:
        planes += table[:, :, coarse]
    out[:] = planes.transpose(0, 2, 1)


def attitude_sums_reference(use_gimbal, angles, bias, resolution, m_uo, m_ui, r_o, nonorth, use_beta,
                            beta, c_bn, out):
    """z_att = C_b^n (g_1 − g_2 + β), the gimbal errors g_s (encoder quantisation and bias,
    non-orthogonality) and the base flexure β, on (B, n) planes: the reference of
    :func:`drinsgen.kernels.unmodelled.attitude_errors`, with its arguments.

    Parameters
    ----------
    use_gimbal : bool
        The gimbal sources on.
    angles : (2, 2, n)
        The encoders' true angles α, β per system (rad).
    bias : (B, 2, 2)
        The encoders' biases (rad).
    resolution : float
        The encoders' resolution (rad).
    m_uo, m_ui : (2, 3, n)
        The mounted directions of the outer and inner encoder errors' terms
        (:meth:`UnmodelledErrors.observation_errors`).
    r_o : (2, n, 3, 3)
        M R_o(α), which turns the non-orthogonality's term.
    nonorth : (B, 2, 3)
        The axes' non-orthogonality ν (rad).
    use_beta : bool
        The flexure on.
    beta : (B, 3, n)
        The flexure β^b (rad).
    c_bn : (n, 3, 3)
        C_b^n at the sample times.
    out : (B, n, 9) float64
        Its attitude rows 0-2 are added to.
    """
    B, n = out.shape[0], out.shape[1]
    body = np.zeros((B, 3, n))  # g_1 − g_2 + β, base (body) axes
    if use_gimbal:
        for s, sign in ((0, 1.0), (1, -1.0)):
            a, b_ = angles[s, 0], angles[s, 1]
            enc = bias[:, s]
            e_a = rl.quantise(torch.from_numpy(a[None] + enc[:, :1]), resolution).numpy() - a[None]
            e_b = rl.quantise(torch.from_numpy(b_[None] + enc[:, 1:]), resolution).numpy() - b_[None]
            nu = nonorth[:, s]
            for r in range(3):
                g = e_a * m_uo[s, r] + e_b * m_ui[s, r]
                for c in range(3):
                    g -= nu[:, c, None] * r_o[s, None, :, r, c]
                body[:, r] += sign * g
    if use_beta:
        body += beta
    for r in range(3):
        plane = out[:, :, r]
        for c in range(3):
            plane += c_bn[None, :, r, c] * body[:, c]


def flicker_steps_reference(decay, scale, w, state, table):
    """The flicker's components over m more coarse intervals and their sum at each
    (see :func:`drinsgen.kernels.unmodelled.flicker_steps`, its arguments): per interval
    x ← a x + (σ √(1 − a²)) w on (B, 12, K) arrays, and the sum over the K components.

    Parameters
    ----------
    decay : (K,) float64
        a_c = e^{−Δ/τ_c}.
    scale : (12, K) float64
        σ_c √(1 − a_c²) per sensor.
    w : (B, m, 12, K) float64
        Standard normals, one per interval and component.
    state : (B, 12, K) float64
        The components at the last interval; advanced in place to the m-th new one.
    table : (B, 12, m + 1) float64
        Written: the sum of the components at the last interval, then at each new one.
    """
    drive = w * scale[None, None]
    table[..., 0] = state.sum(-1)
    for j in range(w.shape[1]):  # m is n / 10 per chunk: a short loop
        state[...] = decay * state + drive[:, j]
        table[..., j + 1] = state.sum(-1)


def flexure_filter_reference(b, a, x, zi):
    """The wave flexure's AR(2) filter along the last axis: ``scipy.signal.lfilter``.

    Parameters
    ----------
    b : (1,) float64
        The drive's gain.
    a : (3,) float64
        [1, −a₁, −a₂].
    x : (B, 3, n) float64
        Standard normals.
    zi : (B, 3, 2) float64
        The filter's delays at the start (lfilter's ``zi``).

    Returns
    -------
    y : (B, 3, n) float64
        The filtered sequence.
    zf : (B, 3, 2) float64
        The delays at the end.
    """
    from scipy.signal import lfilter  # here: scipy.signal takes 0.75 s to import
    return lfilter(b, a, x, axis=-1, zi=zi)


def flicker_steps_compiled(*args):
    """:func:`flicker_steps_reference` by the kernel :func:`drinsgen.kernels.unmodelled.flicker_steps`.

    Parameters
    ----------
    *args
        The 5 arguments of :func:`flicker_steps_reference`, in its order (``state`` and
        ``table`` written).
    """
    from ..kernels import unmodelled as kernel
    kernel.flicker_steps(*args)


def flexure_filter_compiled(b, a, x, zi):
    """:func:`flexure_filter_reference` by the kernel
    :func:`drinsgen.kernels.unmodelled.second_order_filter` (the same bits).

    Parameters and returns as :func:`flexure_filter_reference`.
    """
    from ..kernels import unmodelled as kernel
    if len(a) != 3 or a[0] != 1.0 or len(b) > 3:
        raise ValueError(f"flexure filter: a = {list(a)}, b = {list(b)}; allowed: a = [1, a₁, a₂], "
                         "b of at most 3 terms")
    b3 = np.zeros(3)
    b3[:len(b)] = b
    y, zf = np.empty_like(x), np.array(zi, dtype=np.float64)
    kernel.second_order_filter(b3, np.asarray(a, dtype=np.float64), np.ascontiguousarray(x), zf, y)
    return y, zf


def sensor_sums_compiled(*args):
    """:func:`sensor_sums_reference` by the kernel :func:`drinsgen.kernels.unmodelled.sensor_errors`.

    Parameters
    ----------
    *args
        The 13 arguments of :func:`sensor_sums_reference`, in its order (``out`` written).
    """
    from ..kernels import unmodelled as kernel
    kernel.sensor_errors(*args)


def attitude_sums_compiled(*args):
    """:func:`attitude_sums_reference` by the kernel :func:`drinsgen.kernels.unmodelled.attitude_errors`.

    Parameters
    ----------
    *args
        The 12 arguments of :func:`attitude_sums_reference`, in its order (``out`` added to).
    """
    from ..kernels import unmodelled as kernel
    kernel.attitude_errors(*args)


__all__ = ["UnmodelledErrors", "any_unmodelled", "sensor_sums_reference", "attitude_sums_reference",
           "flicker_steps_reference", "flexure_filter_reference", "sensor_sums_compiled",
           "attitude_sums_compiled", "flicker_steps_compiled", "flexure_filter_compiled"]
