"""Batched strapdown mechanisation of one system (ENU, WGS-84), from IMU increments.

Per update interval T = 2 dt, from the two IMU samples (Δθ₁, Δv₁), (Δθ₂, Δv₂) in the
sensor axes s (Titterton & Weston ch. 11; Savage's two-sample coning and sculling
corrections), Δθ = Δθ₁ + Δθ₂, Δv = Δv₁ + Δv₂:

    φ     = Δθ + (2/3) Δθ₁ × Δθ₂                               coning
    Δv_s  = Δv + ½ Δθ × Δv + (1/6) Δθ × (Δθ × Δv)              rotation
            + (2/3)(Δθ₁ × Δv₂ + Δv₁ × Δθ₂)                     sculling
    ζ     = (ω_ie^n + ω_en^n) T                                nav-frame rotation
    δh    = h + ½ v_U T − h_ref                                height error carried to mid-update
    v     ← v + (I − ½ ζ×) C_s^n Δv_s + (g^n − (2ω_ie^n + ω_en^n) × v) T
            − [0, 0, k₂ δh T]                                  depth-gauge damping
    h     ← h + (v_U − k₁ δh) T                                (v_U at mid-interval)
    L     ← L + v_N T / (R_M(L) + h),  λ ← λ + v_E T / ((R_N + h) cos L)
            (v and h at mid-interval; R_M at the update's first latitude, R_N and cos L
            at mid-interval)
    C_s^n ← exp(−ζ×) C_s^n exp(φ×)                             (as a unit quaternion)

The corrections use the two samples of the same update only, so a gimbal flip, which
starts and stops on a whole second (an even sample), never falls between the samples a
correction combines: the one-sample-plus-previous forms read such a rate step as coning
and sculling, and with the ship's sway that leaves ~0.01″ and ~10⁻³ m/s per hour.  The
third-order rotation term removes the (1/6)ω²T³ error of a flip across gravity.

g^n = [0, 0, −g(L, h)] is WGS-84 normal gravity (:func:`drinsgen.model.earth.gravity`); the
damping gains k₁ and k₂ = ω_v² + ∂g/∂h (the gravity model's free-air gradient,
3.086·10⁻⁶ s⁻², ≈ 2g/R) are those of the error model
(:func:`drinsgen.model.error_model.vertical_damping_gains`), so that linearising this loop gives
exactly the vertical channel of :mod:`drinsgen.model.error_model`.

The recursion has one eager reference, :func:`mechanise_reference` (PyTorch, batched, the
specification and test oracle, and the device path), and one compiled CPU kernel,
:func:`drinsgen.kernels.strapdown.mechanise`, tested against it to rounding;
:class:`StrapdownSystem` runs the one its run chose (:func:`mechanise_eager` or
:func:`mechanise_compiled`).
"""

from __future__ import annotations

import numpy as np
import torch

from ..model import earth
from ..model.error_model import vertical_damping_gains


def dcm_to_quaternion(c: torch.Tensor) -> torch.Tensor:
    """(…, 3, 3) rotation matrices → (…, 4) unit quaternions [q0, q1, q2, q3], q0 ≥ 0
    (Shepperd's method: the largest of the four candidates, no loss of precision).

    Parameters
    ----------
    c : (…, 3, 3) float64
        Rotation matrices (orthonormal, determinant 1).

    Returns
    -------
    (…, 4) float64: q with C(q) = c (:func:`quaternion_to_dcm`), q0 ≥ 0.
    """
    tr = c[..., 0, 0] + c[..., 1, 1] + c[..., 2, 2]
    cand = torch.stack([1 + tr, 1 + 2 * c[..., 0, 0] - tr, 1 + 2 * c[..., 1, 1] - tr,
                        1 + 2 * c[..., 2, 2] - tr], -1)
    i = torch.argmax(cand, -1, keepdim=True)
    s = torch.sqrt(torch.gather(cand, -1, i).squeeze(-1)) * 2  # 4·|q_i|
    q = torch.stack([
        torch.stack([s / 4, (c[..., 2, 1] - c[..., 1, 2]) / s, (c[..., 0, 2] - c[..., 2, 0]) / s,
                     (c[..., 1, 0] - c[..., 0, 1]) / s], -1),
        torch.stack([(c[..., 2, 1] - c[..., 1, 2]) / s, s / 4, (c[..., 0, 1] + c[..., 1, 0]) / s,
                     (c[..., 0, 2] + c[..., 2, 0]) / s], -1),
        torch.stack([(c[..., 0, 2] - c[..., 2, 0]) / s, (c[..., 0, 1] + c[..., 1, 0]) / s, s / 4,
                     (c[..., 1, 2] + c[..., 2, 1]) / s], -1),
        torch.stack([(c[..., 1, 0] - c[..., 0, 1]) / s, (c[..., 0, 2] + c[..., 2, 0]) / s,
                     (c[..., 1, 2] + c[..., 2, 1]) / s, s / 4], -1)], -2)
    q = torch.gather(q, -2, i.unsqueeze(-1).expand(*i.shape[:-1], 1, 4)).squeeze(-2)
    return q * torch.sign(q[..., :1] + (q[..., :1] == 0))


def quaternion_to_dcm(q: torch.Tensor) -> torch.Tensor:
    """(…, 4) unit quaternions → (…, 3, 3) C(q) (vector rotation, C v = q ⊗ v ⊗ q*).

    Parameters
    ----------
    q : (…, 4) float64
        Unit quaternions [q0, q1, q2, q3], scalar first.

    Returns
    -------
    (…, 3, 3) float64
    """
    q0, q1, q2, q3 = q.unbind(-1)
    return torch.stack([
        torch.stack([q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 - q0 * q3),
                     2 * (q1 * q3 + q0 * q2)], -1),
        torch.stack([2 * (q1 * q2 + q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3,
                     2 * (q2 * q3 - q0 * q1)], -1),
        torch.stack([2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1),
                     q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3], -1)], -2)


def quaternion_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(…, 4) Hamilton product a ⊗ b, so that C(a ⊗ b) = C(a) C(b).

    Parameters
    ----------
    a, b : (…, 4) float64
        Quaternions [q0, q1, q2, q3], scalar first (broadcast against each other).

    Returns
    -------
    (…, 4) float64
    """
    a0, a1, a2, a3 = a.unbind(-1)
    b0, b1, b2, b3 = b.unbind(-1)
    return torch.stack([a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
                        a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                        a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
                        a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0], -1)


def rotation_vector_to_quaternion(r: torch.Tensor) -> torch.Tensor:
    """(…, 3) rotation vector r (rad) → (…, 4) unit quaternion [cos(|r|/2), sin(|r|/2) r/|r|]
    (series 1 − |r|²/8, ½ − |r|²/48 below |r| = 10⁻⁸ rad), so that C = exp(r×).

    Parameters
    ----------
    r : (…, 3) float64
        Rotation vectors (rad).

    Returns
    -------
    (…, 4) float64
    """
    x, y, z = r.unbind(-1)
    a2 = x * x + y * y + z * z
    a = torch.sqrt(a2)
    small = a2 < 1e-16
    c = torch.where(small, 1.0 - a2 / 8.0, torch.cos(0.5 * a))
    s = torch.where(small, 0.5 - a2 / 48.0, torch.sin(0.5 * a) / a)
    return torch.stack([c, s * x, s * y, s * z], -1)


def mechanise_reference(dtheta: torch.Tensor, dv: torch.Tensor, bias: torch.Tensor,
                        noise: torch.Tensor | None, steps_per_out: int, dt: float,
                        h_ref: torch.Tensor, k1: float, k2: float, quat: torch.Tensor,
                        vel: torch.Tensor, pos: torch.Tensor):
    """Advance B strapdown solutions over n = n_out · steps_per_out IMU samples: the eager
    reference of :func:`drinsgen.kernels.strapdown.mechanise`, the equations of this
    module's docstring in the kernel's order.

    Parameters
    ----------
    dtheta, dv : (n, 3) float64
        Ideal angle (rad) and velocity (m/s) increments in the sensor axes, shared by the
        batch; two consecutive samples form one update of T = 2 dt.
    bias : (B, n_out, 6) float64
        Gyro drift (rad/s) and accelerometer bias (m/s²) in the sensor axes, constant over
        each output step.
    noise : (B, n, 6) float64, (B, 0, 6) or None
        Increments (rad, m/s) added to every sample as they are; none if empty or None.
    steps_per_out : int
        Samples per output step (even).
    dt : float
        Sample interval (s).
    h_ref : (n/2,) float64
        The depth gauge's height (m) at the IMU at the middle of every update.
    k1, k2 : float
        Vertical damping gains (1/s, 1/s²).
    quat : (B, 4) float64
        C_s^n as a unit quaternion [q0, q1, q2, q3]; updated in place.
    vel : (B, 3) float64
        v (m/s, E, N, U); updated in place.
    pos : (B, 3) float64
        [L (rad), λ (rad), h (m)]; updated in place.

    Returns
    -------
    out_q (B, n_out, 4), out_v (B, n_out, 3), out_p (B, n_out, 3) : the state at the end of
    every output step.  The state arguments hold the last one, so that a next call goes on.
    """
    n_out = bias.shape[1]
    per = steps_per_out // 2  # updates per output step
    if n_out == 0:
        return quat.new_empty(quat.shape[0], 0, 4), vel.new_empty(vel.shape[0], 0, 3), \
            pos.new_empty(pos.shape[0], 0, 3)
    T = 2.0 * dt  # update interval
    # samples with the sensor errors: Δθ + ε dt (+ noise), Δv + ∇ dt (+ noise)
    err = torch.repeat_interleave(bias * dt, steps_per_out, dim=1)  # (B, n, 6)
    th = dtheta + err[..., :3]
    du = dv + err[..., 3:]
    if noise is not None and noise.shape[1] > 0:
        th = th + noise[..., :3]
        du = du + noise[..., 3:]
    th1, th2, du1, du2 = th[:, 0::2], th[:, 1::2], du[:, 0::2], du[:, 1::2]  # (B, n/2, 3)
    cross = torch.linalg.cross
    # Δθ = Δθ₁ + Δθ₂,  Δv = Δv₁ + Δv₂
    th, du = th1 + th2, du1 + du2
    # φ = Δθ + (2/3) Δθ₁ × Δθ₂                                    (coning)
    phi = th + (2.0 / 3.0) * cross(th1, th2)
    # Δv_s = Δv + ½ Δθ × Δv + (2/3)(Δθ₁ × Δv₂ + Δv₁ × Δθ₂)         (rotation, sculling)
    r = cross(th, du)
    dv_s = du + 0.5 * r + (2.0 / 3.0) * (cross(th1, du2) + cross(du1, th2))
    # Δv_s += (1/6) Δθ × (Δθ × Δv)                                 (third-order rotation)
    dv_s = dv_s + cross(th, r) / 6.0

    q, v = quat.clone(), vel.clone()
    lat, lon, h = pos.unbind(-1)
    zero = torch.zeros_like(lat)
    out_q, out_v, out_p = [], [], []
    for i in range(n_out * per):
        # earth model at the start of the interval: R_M + h, g, ω_ie^n, ω_en^n
        r_mh = earth.radii(lat, h)[0]
        g = earth.gravity(lat, h)
        w_ie = earth.earth_rate_enu(lat)
        w_en = earth.transport_rate_enu(lat, h, v)
        # ζ = (ω_ie^n + ω_en^n) T                                  (nav-frame rotation)
        zeta = (w_ie + w_en) * T
        # f = C_s^n Δv_s
        f = (quaternion_to_dcm(q) @ dv_s[:, i].unsqueeze(-1)).squeeze(-1)
        # f ← (I − ½ ζ×) f
        f = f - 0.5 * cross(zeta, f)
        # c = 2 ω_ie^n + ω_en^n                                    (Coriolis)
        c = 2.0 * w_ie + w_en
        # δh = h + ½ v_U T − h_ref, the height error at mid-update, where the gauge reads
        dh = h + 0.5 * v[:, 2] * T - h_ref[i]
        # g^n = [0, 0, −(g + k₂ δh)]                              (gravity, damped)
        g_n = torch.stack([zero, zero, -(g + k2 * dh)], -1)
        # v' = v + f − (c × v) T + g^n T
        v1 = v + f - cross(c, v) * T + g_n * T
        # v̄ = ½ (v + v')
        vm = 0.5 * (v + v1)
        # h' = h + (v̄_U − k₁ δh) T
        h1 = h + (vm[:, 2] - k1 * dh) * T
        # h̄ = ½ (h + h')
        hm = 0.5 * (h + h1)
        # L' = L + v̄_N T / (R_M + h̄)                             (R_M at the first L)
        lat1 = lat + vm[:, 1] * T / (r_mh - h + hm)
        # L̄ = ½ (L + L')
        latm = 0.5 * (lat + lat1)
        # λ' = λ + v̄_E T / ((R_N(L̄) + h̄) cos L̄)
        lon = lon + vm[:, 0] * T / (earth.radii(latm, hm)[1] * torch.cos(latm))
        lat, h, v = lat1, h1, v1
        # q ← q ⊗ q(φ)                                            (body rotation)
        q = quaternion_multiply(q, rotation_vector_to_quaternion(phi[:, i]))
        # q ← q(−ζ) ⊗ q                                           (nav-frame rotation)
        q = quaternion_multiply(rotation_vector_to_quaternion(-zeta), q)
        # q ← q / |q|
        q = q / torch.sqrt((q * q).sum(-1, keepdim=True))
        if (i + 1) % per == 0:
            out_q.append(q)
            out_v.append(v)
            out_p.append(torch.stack([lat, lon, h], -1))
    quat.copy_(q)
    vel.copy_(v)
    pos.copy_(torch.stack([lat, lon, h], -1))
    return torch.stack(out_q, 1), torch.stack(out_v, 1), torch.stack(out_p, 1)


class StrapdownSystem:
    """B strapdown solutions of one system, advanced chunk by chunk.

    ``start(c_sn, v, pos)`` sets the initial solution (B, …); ``run(dtheta, dv, bias,
    steps_per_out, h_gauge, noise)`` advances it and returns (C_s^n (B, n_out, 3, 3),
    v (B, n_out, 3), pos (B, n_out, 3)) at the end of every output step.

    Parameters
    ----------
    batch : int
        B.
    dt_s : float
        The IMU sample interval (s).
    vertical_period_s : float
        The depth-gauge damping loop's period (s).
    mechanise : callable
        The implementation: :func:`mechanise_compiled` (the kernel
        :func:`drinsgen.kernels.strapdown.mechanise`) or :func:`mechanise_eager` (the
        reference :func:`mechanise_reference`), chosen for a run by its
        :class:`~drinsgen.truth.steps.TruthSteps`.
    """

    def __init__(self, batch: int, dt_s: float, vertical_period_s: float, mechanise):
        self.B, self.dt = batch, float(dt_s)
        self.mechanise = mechanise
        k1, wv2 = vertical_damping_gains(vertical_period_s)
        self.k1, self.k2 = k1, wv2 + earth.FREE_AIR_GRADIENT
        self.quat = self.vel = self.pos = None  # (B, 4), (B, 3), (B, 3) float64 tensors

    def start(self, c_sn, v, pos):
        """Set the initial solution (each broadcast to the batch and copied).

        Parameters
        ----------
        c_sn : (B, 3, 3) or (3, 3) float64
            C_s^n, the IMU's attitude.
        v : (B, 3) or (3,) float64
            Velocity (m/s, E, N, U).
        pos : (B, 3) or (3,) float64
            [L (rad), λ (rad), h (m)].
        """
        f64 = lambda t: torch.as_tensor(t, dtype=torch.float64)  # noqa: E731
        own = lambda t, k: t.expand(self.B, k).clone(  # noqa: E731
            memory_format=torch.contiguous_format)  # the solution's own memory
        self.quat = own(dcm_to_quaternion(f64(c_sn)), 4)
        self.vel, self.pos = own(f64(v), 3), own(f64(pos), 3)

    def run(self, dtheta, dv, bias, steps_per_out: int, h_gauge, noise=None):
        """Advance the solutions over n IMU samples (by ``self.mechanise``, the run's choice).

        Parameters
        ----------
        dtheta, dv : (n, 3) float64 array or tensor
            Ideal angle (rad) and velocity (m/s) increments in the sensor axes, shared by the
            batch, n = n_out · steps_per_out.
        bias : (B, n_out, 6) float64
            Gyro drift (rad/s) and accelerometer bias (m/s²) over each output step.
        steps_per_out : int
            Samples per output step (even: two samples form one update).
        h_gauge : (n/2,) float64 or float
            The depth gauge's height at this IMU (m) at the middle of every two-sample update.
        noise : (B, n, 6) float64, optional
            Increments (rad, m/s) added to every sample; none if None.

        Returns
        -------
        c_sn : (B, n_out, 3, 3) float64
            C_s^n at the end of every output step.
        v : (B, n_out, 3) float64
            Velocity (m/s, E, N, U).
        pos : (B, n_out, 3) float64
            [L (rad), λ (rad), h (m)].

        Raises
        ------
        ValueError
            ``dtheta`` has not n_out · steps_per_out samples, or ``steps_per_out`` is odd.
        """
        n_out = bias.shape[1]
        if dtheta.shape[0] != n_out * steps_per_out or steps_per_out % 2:
            raise ValueError("strapdown: need n_out·steps_per_out increments, steps_per_out even")
        return self.mechanise(self, dtheta, dv, bias, steps_per_out, h_gauge, noise)


def mechanise_eager(sd: StrapdownSystem, dtheta, dv, bias, steps_per_out: int, h_gauge, noise):
    """:meth:`StrapdownSystem.run` by the eager reference :func:`mechanise_reference`
    (its state tensors advanced in place).

    Parameters and returns as :meth:`StrapdownSystem.run`, with ``sd`` the system whose
    solutions advance.
    """
    def f64(t):  # a read-only array (a broadcast bias) is copied, not shared
        if isinstance(t, np.ndarray) and not t.flags.writeable:
            t = np.array(t)
        return torch.as_tensor(t, dtype=torch.float64)
    h_gauge = f64(h_gauge).expand(dtheta.shape[0] // 2)
    q, v, p = mechanise_reference(
        f64(dtheta), f64(dv), f64(bias), None if noise is None else f64(noise),
        int(steps_per_out), sd.dt, h_gauge, sd.k1, sd.k2, sd.quat, sd.vel, sd.pos)
    return quaternion_to_dcm(q), v, p


def mechanise_compiled(sd: StrapdownSystem, dtheta, dv, bias, steps_per_out: int, h_gauge, noise):
    """:meth:`StrapdownSystem.run` by the kernel :func:`drinsgen.kernels.strapdown.mechanise`
    (the same numbers to rounding; the state tensors' memory updated in place).

    Parameters and returns as :func:`mechanise_eager`.
    """
    from ..kernels.strapdown import mechanise  # here: importing Numba costs every command 0.14 s
    n_out = bias.shape[1]
    f64 = lambda t: np.ascontiguousarray(  # noqa: E731
        t.numpy() if isinstance(t, torch.Tensor) else t, np.float64)
    h_gauge = np.ascontiguousarray(np.broadcast_to(np.asarray(h_gauge, np.float64),
                                                   (dtheta.shape[0] // 2,)))
    noise = np.zeros((sd.B, 0, 6)) if noise is None else f64(noise)
    out_q = np.empty((sd.B, n_out, 4))
    out_v = np.empty((sd.B, n_out, 3))
    out_p = np.empty((sd.B, n_out, 3))
    mechanise(f64(dtheta), f64(dv), f64(bias), noise, int(steps_per_out), sd.dt,
              h_gauge, sd.k1, sd.k2, sd.quat.numpy(), sd.vel.numpy(),
              sd.pos.numpy(), out_q, out_v, out_p)
    q = torch.from_numpy(out_q)
    return quaternion_to_dcm(q), torch.from_numpy(out_v), torch.from_numpy(out_p)

__all__ = ["dcm_to_quaternion", "quaternion_to_dcm", "mechanise_reference", "StrapdownSystem",
           "mechanise_eager", "mechanise_compiled"]
