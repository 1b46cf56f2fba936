"""The strapdown truth (``fidelity=strapdown``): two full strapdown solutions navigate
along the scenario's true motion with the simulated sensors.

The ideal IMU samples of each system (:mod:`drinsgen.truth.imu_samples`) get the sensor
errors of the error-state truth and drive the nonlinear mechanisation
(:mod:`drinsgen.truth.mechanisation`); the navigation computer forms the observations from
the two solutions, and the true state holds the navigation errors (solution minus truth) in
the error model's conventions (φ with C' = (I − φ×) C; δv; δL, δλ, δh), at every filter
step.  The 24 h cross-checks of this path against the linear error model live with their
tests (``tests/truth/strapdown_helpers.py``).
"""

from __future__ import annotations

import torch

from ..model import earth
from ..model.attitude import attitude_error, skew
from ..model.error_model import joint_state, per_system
from ..model.observation import observe_solutions
from ..model.scenario import Scenario, system_mounting
from ..model.streams import DATASET
from .error_state import N_NOISE_CHANNELS, TruthSimulator
from .imu_samples import gauge_heights, imu_to_nav, increments, lever_arm_attitude
from .mechanisation import StrapdownSystem


def lever_arm(scenario: Scenario, system: int):
    """Lever arm of ``system``'s IMU from the reference point (system 0's), or None.

    Parameters
    ----------
    scenario : Scenario
        Its ``lever_arm_m`` is system 2's (body axes, m).
    system : {0, 1}
        0 for system 1, 1 for system 2.

    Returns
    -------
    (3,) float64 (m, body axes), or None for system 1 or a zero lever arm.
    """
    if system == 0 or not any(scenario.lever_arm_m):
        return None
    return torch.tensor(scenario.lever_arm_m, dtype=torch.float64)


def truth_navigation(scenario: Scenario, system: int, t_s: torch.Tensor):
    """The true navigation of system ``system``, at its own IMU's location and in its own
    ENU frame.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    system : {0, 1}
        0 for system 1, 1 for system 2.
    t_s : (T,) float64
        Times since the start of navigation (s).

    Returns
    -------
    c_sn : (T, 3, 3) float64
        C_s^n.
    v : (T, 3) float64
        Velocity, ENU (m/s).
    pos : (T, 3) float64
        [L, λ (rad), h (m)].
    """
    sc = scenario
    mount = system_mounting(sc, system)
    lever = lever_arm(sc, system)
    if lever is not None:
        c_sn, _, p = lever_arm_attitude(sc.motion, sc.rotation, sc.offsets_s[system], mount,
                                        lever, t_s)
        return c_sn, p["v"], torch.stack([p["lat"], p["lon"], p["h"]], -1)
    nav = sc.motion.sample(t_s)
    c_sn = imu_to_nav(sc.motion, sc.rotation, sc.offsets_s[system], mount, t_s, nav)
    return c_sn, nav["v"], torch.stack([nav["lat"], nav["lon"], nav["h"]], -1)


class StrapdownTruthSimulator(TruthSimulator):
    """The truth of ``fidelity=strapdown``: two full strapdown solutions navigate with the
    simulated sensors, and the observations are formed from their outputs.

    Same random draws as :class:`TruthSimulator` (IMU errors, initial alignment errors,
    noise, faults), so a trajectory's sensors are the same in both fidelities.  Per filter
    step k the sensors of system s carry the bias of that step (residual + instability +
    fault) and the step's white-noise increment spread evenly over its IMU samples (the
    navigation errors respond to the integral of the noise, not to its sub-second shape).
    The navigation computer's side, which is all the filter sees, forms per step::

        C_b^n(s) = Ĉ_s^n (M_s C_s^b(encoders))ᵀ       attitude of the ship from system s
        z = [φ(Ĉ_b^n(1), Ĉ_b^n(2)) (3), v̂_E1 − v̂_E2, v̂_N1 − v̂_N2, L̂_1 − L̂_2, λ̂_1 − λ̂_2,
             ĥ_1 − h_gauge, ĥ_2 − h_gauge] + noise

    with system 2's velocity and position first brought to system 1's location through the
    calibrated lever arm (:meth:`_to_reference`).  ``x_true`` holds the
    strapdown navigation errors (solution minus truth) and the sensor biases, in the joint
    30-state order, like the error-state truth.

    Parameters
    ----------
    scenario : Scenario
        The scenario (``imu_rate_hz``, ``vertical_damping_period_s``, the systems' mounting
        and lever arms, and all :class:`TruthSimulator` reads).
    indices : sequence of int
        The B trajectories' global indices.
    namespace : int
        The random namespace (:data:`~drinsgen.model.streams.DATASET` or the calibration's).
    device : str or torch.device
        Where the outputs go; the simulation itself runs on the CPU.
    labels : FaultLabels, optional
        The B trajectories' fault labels; drawn from the fault design when None.
    steps : TruthSteps
        The implementation of each stage (keyword only): the normals and the mechanisation.
    """

    def __init__(self, scenario: Scenario, indices, namespace: int = DATASET, device="cpu",
                 labels=None, *, steps):
        # the sensor errors from the eager path (the mechanisation is the cost), the noise and
        # the mechanisation from the kernels or their references (``steps``), on the CPU
        super().__init__(scenario, indices, namespace, "cpu", labels, steps=steps)
        sc = scenario
        self.out_device = torch.device(device)
        dt_imu = 1.0 / sc.imu_rate_hz
        self.dt_imu, self.per_step = dt_imu, int(round(sc.dt_s / dt_imu))
        self.mounts = [system_mounting(sc, k) for k in (0, 1)]
        self.systems = []
        B = len(self.indices)
        for s in (0, 1):
            c0, v0, p0 = truth_navigation(sc, s, torch.zeros(1, dtype=torch.float64))
            e0 = self.nav[:, s]
            sd = StrapdownSystem(B, dt_imu, sc.vertical_damping_period_s, steps.mechanise)
            sd.start(torch.linalg.matrix_exp(skew(-e0[:, :3])) @ c0, v0 + e0[:, 3:6],
                     p0 + e0[:, 6:9])
            self.systems.append(sd)

    def step_chunk(self, nominal, keep_truth: bool = True):  # the truth is always formed
        """Mechanise both systems over one chunk of n filter steps (``per_step`` IMU samples
        each) and form the observations from their solutions.

        Parameters
        ----------
        nominal : NominalChunk
            The chunk: its first step k0 and times t_s (n,) (s); Φ_k is not used.
        keep_truth : bool
            Ignored: the truth is formed anyway (it is the solutions' error).

        Returns
        -------
        x_true : (B, n, 30) float64
            The strapdown navigation errors (solution minus truth) and the sensor biases,
            in the joint 30-state order, SI.
        z : (B, n, 9) float64
            The observations formed from the two solutions, SI.
        """
        sc = self.s
        n = nominal.t_s.shape[0]
        noise = torch.from_numpy(self.noise.next(n, N_NOISE_CHANNELS, self.steps.normals))
        t_s = nominal.t_s.cpu()
        bias_seq, bias_prev, white, obs_noise = self.sensor_errors(t_s, noise)
        # sensor errors over each step, rad/s and m/s² (the unmodelled ones to first order)
        rate = bias_prev + self.extra_errors(t_s) + white / sc.dt_s
        t0 = nominal.k0 * sc.dt_s
        nav_err, c_bn, vel, pos = [], [], [], []
        for s in (0, 1):
            err = torch.cat([rate[..., 3 * s:3 * s + 3], rate[..., 6 + 3 * s:9 + 3 * s]], -1)
            lever = lever_arm(sc, s)
            dth, dv = increments(sc.motion, sc.rotation, sc.offsets_s[s], self.mounts[s], t0,
                                 n * self.per_step, self.dt_imu, lever)
            ct, vt, pt = truth_navigation(sc, s, t_s)
            # the depth gauge beside each IMU reads its height
            gauge = gauge_heights(sc.motion, lever, t0, n * self.per_step // 2, 2 * self.dt_imu)
            c, v, p = self.systems[s].run(dth.numpy(), dv.numpy(), err.numpy(), self.per_step,
                                          gauge.numpy())
            nav_err.append(torch.cat([attitude_error(c, ct.unsqueeze(0)), v - vt, p - pt], -1))
            c_sb = self.mounts[s] @ sc.rotation.imu_to_body(t_s - sc.offsets_s[s])
            cb = c @ c_sb.transpose(-1, -2)
            if lever is not None:
                last = dth.view(n, self.per_step, 3)[:, -2:] + err[..., None, :3] * self.dt_imu
                cb, v, p = self._to_reference(cb, v, p, last, c_sb, t_s - sc.offsets_s[s], lever)
            c_bn.append(cb)
            vel.append(v)
            pos.append(p)
        h_gauge = sc.motion.height_m  # the reference point's, where system 2 was brought
        z = self.observed(observe_solutions(c_bn, vel, pos, h_gauge, obs_noise), t_s)
        self.bias = bias_seq[:, -1]
        x_true = joint_state(torch.stack(nav_err, 2), per_system(bias_seq))
        return x_true.to(self.out_device), z.to(self.out_device)

    def _to_reference(self, c_bn, v, p, last_dtheta, c_sb, t_gimbal_s, lever):
        """The navigation computer's lever-arm compensation of system 2's solution to the
        reference point, with its own estimates only: d̂ = Ĉ_b^n r, position minus d̂ (to
        first order), velocity minus Ĉ_b^n (ω̂_nb^b × r), where ω̂_nb^b comes from the gyros
        (the last two samples of the step, extrapolated to its end: (3Δθ₂ − Δθ₁)/2dt), the
        encoder rates and the solution's own ω_in^n; attitude and velocity turned from the
        IMU's local-level frame to the reference point's, C_np^nr = I + θ̂× with
        θ̂ = [−δL̂, δλ̂ cos L, δλ̂ sin L] (0.6″ for 20 m).  Shapes (B, n, …)."""
        dt = self.dt_imu
        w_is = (1.5 * last_dtheta[..., 1, :] - 0.5 * last_dtheta[..., 0, :]) / dt
        w_bs = self.s.rotation.rate_in_imu(t_gimbal_s - 0.5 * dt)
        w_in = earth.earth_rate_enu(p[..., 0]) + earth.transport_rate_enu(p[..., 0], p[..., 2], v)
        w_nb = (c_sb @ (w_is - w_bs).unsqueeze(-1)).squeeze(-1) \
            - (c_bn.transpose(-1, -2) @ w_in.unsqueeze(-1)).squeeze(-1)
        d = (c_bn @ lever.view(3, 1)).squeeze(-1)
        v_ref = v - (c_bn @ torch.linalg.cross(w_nb, lever.expand_as(w_nb)).unsqueeze(-1)).squeeze(-1)
        r_mh, r_nh = earth.radii(p[..., 0], p[..., 2])
        dlat, dlon = d[..., 1] / r_mh, d[..., 0] / (r_nh * torch.cos(p[..., 0]))
        p_ref = torch.stack([p[..., 0] - dlat, p[..., 1] - dlon, p[..., 2] - d[..., 2]], -1)
        theta = torch.stack([-dlat, dlon * torch.cos(p[..., 0]), dlon * torch.sin(p[..., 0])], -1)
        turn = torch.eye(3, dtype=torch.float64) + skew(theta)
        v_ref = (turn @ v_ref.unsqueeze(-1)).squeeze(-1)
        return turn @ c_bn, v_ref, p_ref


__all__ = ["lever_arm", "truth_navigation", "StrapdownTruthSimulator"]
