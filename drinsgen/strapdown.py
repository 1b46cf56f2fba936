"""Batched strapdown mechanisation of one system (ENU, WGS-84), from IMU increments.

Per update interval T = 2 dt, from the two IMU samples (Δθ₁, Δv₁), (Δθ₂, Δv₂) in the
sensor axes s (Titterton & Weston ch. 11; Savage's two-sample coning and sculling
corrections), Δθ = Δθ₁ + Δθ₂, Δv = Δv₁ + Δv₂:

    φ     = Δθ + (2/3) Δθ₁ × Δθ₂                               coning
    Δv_s  = Δv + ½ Δθ × Δv + (1/6) Δθ × (Δθ × Δv)              rotation
            + (2/3)(Δθ₁ × Δv₂ + Δv₁ × Δθ₂)                     sculling
    ζ     = (ω_ie^n + ω_en^n) T                                nav-frame rotation
    v     ← v + (I − ½ ζ×) C_s^n Δv_s + (g^n − (2ω_ie^n + ω_en^n) × v) T
            − [0, 0, k₂ (h − h_ref) T]                         depth-gauge damping
    h     ← h + (v_U − k₁ (h − h_ref)) T
    L     ← L + v_N T / (R_M + h),  λ ← λ + v_E T / ((R_N + h) cos L)
            (v, L, h at mid-interval)
    C_s^n ← exp(−ζ×) C_s^n exp(φ×)                             (as a unit quaternion)

The corrections use the two samples of the same update only, so a gimbal flip, which
starts and stops on a whole second (an even sample), never falls between the samples a
correction combines: the one-sample-plus-previous forms read such a rate step as coning
and sculling, and with the ship's sway that leaves ~0.01″ and ~10⁻³ m/s per hour.  The
third-order rotation term removes the (1/6)ω²T³ error of a flip across gravity.

g^n = [0, 0, −g(L, h)] is WGS-84 normal gravity (:func:`drinsgen.earth.gravity`); the
damping gains k₁, k₂ = ω_v² + 2g/R are those of the error model
(:func:`drinsgen.error_model.vertical_damping_gains`), so that linearising this loop gives
exactly the vertical channel of :mod:`drinsgen.error_model`.

The kernel runs each trajectory sequentially in its own thread (a strapdown recursion has
no parallelism in time worth the trouble at 100 Hz: a step is ~300 flops), the batch in
parallel; the sensors' errors (bias per output step, optional white noise per sample) are
added inside, so the ideal increments are computed once and shared by the batch.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from numba import njit, prange

from . import earth, lanes  # noqa: F401  (lanes first: sets the vector width)
from .error_model import vertical_damping_gains

_FLAGS = dict(cache=True, error_model="numpy", boundscheck=False)

_A, _E2, _W = earth.A, earth.E2, earth.OMEGA_IE
_GE, _GK, _FREE_AIR = earth.GRAVITY_EQUATOR, earth.SOMIGLIANA_K, earth.FREE_AIR_GRADIENT


@njit(**_FLAGS)
def _qmul(a0, a1, a2, a3, b0, b1, b2, b3):
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


@njit(**_FLAGS)
def _rv2q(x, y, z):
    """Unit quaternion of the rotation vector (x, y, z) (series below 1e-8 rad)."""
    a2 = x * x + y * y + z * z
    if a2 < 1e-16:
        c, s = 1.0 - a2 / 8.0, 0.5 - a2 / 48.0
    else:
        a = math.sqrt(a2)
        c, s = math.cos(0.5 * a), math.sin(0.5 * a) / a
    return c, s * x, s * y, s * z


@njit(**_FLAGS)
def _rotate(q0, q1, q2, q3, x, y, z):
    """C(q) v for the unit quaternion q."""
    c00 = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    c11 = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
    c22 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    c01, c10 = 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q2 + q0 * q3)
    c02, c20 = 2 * (q1 * q3 + q0 * q2), 2 * (q1 * q3 - q0 * q2)
    c12, c21 = 2 * (q2 * q3 - q0 * q1), 2 * (q2 * q3 + q0 * q1)
    return (c00 * x + c01 * y + c02 * z, c10 * x + c11 * y + c12 * z, c20 * x + c21 * y + c22 * z)


@njit(parallel=True, **_FLAGS)
def mechanise(dtheta, dv, bias, noise, steps_per_out, dt, h_ref, k1, k2,
              quat, vel, pos, out_q, out_v, out_p):
    """Advance B trajectories of one system over n = n_out·steps_per_out IMU samples.

    dtheta, dv (n, 3): ideal increments; bias (B, n_out, 6): gyro drift (rad/s) and
    accelerometer bias (m/s²) in IMU axes, constant over each output step; noise (B, n, 6)
    increments added as they are (or shape (B, 0, 6): none); h_ref (n/2,): the depth gauge's
    height (m) at the IMU at the middle of every update.
    State, updated in place: quat (B, 4) C_s^n; vel (B, 3) ENU m/s; pos (B, 3) L, λ (rad), h.
    steps_per_out must be even (two samples per update).  Writes out_q (B, n_out, 4), out_v (B, n_out, 3),
    out_p (B, n_out, 3): the state at the end of every output step."""
    B = quat.shape[0]
    n_out = out_q.shape[1]
    with_noise = noise.shape[1] > 0
    T = 2.0 * dt  # the update interval
    for b in prange(B):
        q0, q1, q2, q3 = quat[b, 0], quat[b, 1], quat[b, 2], quat[b, 3]
        ve, vn, vu = vel[b, 0], vel[b, 1], vel[b, 2]
        lat, lon, h = pos[b, 0], pos[b, 1], pos[b, 2]
        k = 0
        for o in range(n_out):
            ex, ey, ez = bias[b, o, 0] * dt, bias[b, o, 1] * dt, bias[b, o, 2] * dt
            ax, ay, az = bias[b, o, 3] * dt, bias[b, o, 4] * dt, bias[b, o, 5] * dt
            for _ in range(steps_per_out // 2):
                # two samples per update (Δθ1, Δv1 then Δθ2, Δv2), with the sensor errors
                t1x, t1y, t1z = dtheta[k, 0] + ex, dtheta[k, 1] + ey, dtheta[k, 2] + ez
                u1x, u1y, u1z = dv[k, 0] + ax, dv[k, 1] + ay, dv[k, 2] + az
                t2x, t2y, t2z = dtheta[k + 1, 0] + ex, dtheta[k + 1, 1] + ey, dtheta[k + 1, 2] + ez
                u2x, u2y, u2z = dv[k + 1, 0] + ax, dv[k + 1, 1] + ay, dv[k + 1, 2] + az
                if with_noise:
                    t1x += noise[b, k, 0]
                    t1y += noise[b, k, 1]
                    t1z += noise[b, k, 2]
                    u1x += noise[b, k, 3]
                    u1y += noise[b, k, 4]
                    u1z += noise[b, k, 5]
                    t2x += noise[b, k + 1, 0]
                    t2y += noise[b, k + 1, 1]
                    t2z += noise[b, k + 1, 2]
                    u2x += noise[b, k + 1, 3]
                    u2y += noise[b, k + 1, 4]
                    u2z += noise[b, k + 1, 5]
                tx, ty, tz = t1x + t2x, t1y + t2y, t1z + t2z
                ux, uy, uz = u1x + u2x, u1y + u2y, u1z + u2z
                # earth model at the start of the interval
                sl, cl = math.sin(lat), math.cos(lat)
                wden = 1.0 - _E2 * sl * sl
                rn = _A / math.sqrt(wden)
                rmh, rnh = rn * (1.0 - _E2) / wden + h, rn + h
                g = _GE * (1.0 + _GK * sl * sl) / math.sqrt(wden) - _FREE_AIR * h
                wie_n, wie_u = _W * cl, _W * sl
                wen_e, wen_n, wen_u = -vn / rmh, ve / rnh, ve * sl / cl / rnh
                ze, zn, zu = wen_e * T, (wie_n + wen_n) * T, (wie_u + wen_u) * T
                # coning, rotation and sculling (two-sample forms)
                cx = tx + (2.0 / 3.0) * (t1y * t2z - t1z * t2y)
                cy = ty + (2.0 / 3.0) * (t1z * t2x - t1x * t2z)
                cz = tz + (2.0 / 3.0) * (t1x * t2y - t1y * t2x)
                rx, ry, rz = ty * uz - tz * uy, tz * ux - tx * uz, tx * uy - ty * ux  # Δθ × Δv
                sx = ux + 0.5 * rx + (2.0 / 3.0) * ((t1y * u2z - t1z * u2y) + (u1y * t2z - u1z * t2y))
                sy = uy + 0.5 * ry + (2.0 / 3.0) * ((t1z * u2x - t1x * u2z) + (u1z * t2x - u1x * t2z))
                sz = uz + 0.5 * rz + (2.0 / 3.0) * ((t1x * u2y - t1y * u2x) + (u1x * t2y - u1y * t2x))
                # third-order rotation term (1/6) Δθ × (Δθ × Δv): without it a gimbal flip at
                # 10 °/s across gravity leaves (1/6)ω²T³g ≈ 4e-7 m/s per 20 ms update
                sx += (ty * rz - tz * ry) / 6.0
                sy += (tz * rx - tx * rz) / 6.0
                sz += (tx * ry - ty * rx) / 6.0
                # velocity: specific force in n, nav-frame rotation, gravity and Coriolis
                fe, fn, fu = _rotate(q0, q1, q2, q3, sx, sy, sz)
                fe, fn, fu = (fe - 0.5 * (zn * fu - zu * fn), fn - 0.5 * (zu * fe - ze * fu),
                              fu - 0.5 * (ze * fn - zn * fe))
                ce, cn, cu = wen_e, 2.0 * wie_n + wen_n, 2.0 * wie_u + wen_u  # 2ω_ie + ω_en
                dh = h + 0.5 * vu * T - h_ref[k // 2]  # at mid-update, as the gauge
                ve1 = ve + fe - (cn * vu - cu * vn) * T
                vn1 = vn + fn - (cu * ve - ce * vu) * T
                vu1 = vu + fu - (ce * vn - cn * ve) * T - (g + k2 * dh) * T
                # position with mid-interval velocity
                vem, vnm, vum = 0.5 * (ve + ve1), 0.5 * (vn + vn1), 0.5 * (vu + vu1)
                h1 = h + (vum - k1 * dh) * T
                hm = 0.5 * (h + h1)
                lat1 = lat + vnm * T / (rmh - h + hm)
                latm = 0.5 * (lat + lat1)
                sm = math.sin(latm)
                rnm = _A / math.sqrt(1.0 - _E2 * sm * sm) + hm
                lon += vem * T / (rnm * math.cos(latm))
                lat, h = lat1, h1
                ve, vn, vu = ve1, vn1, vu1
                # attitude: C_s^n ← exp(−ζ×) C_s^n exp(φ×)
                b0, b1, b2, b3 = _rv2q(cx, cy, cz)
                q0, q1, q2, q3 = _qmul(q0, q1, q2, q3, b0, b1, b2, b3)
                n0, n1, n2, n3 = _rv2q(-ze, -zn, -zu)
                q0, q1, q2, q3 = _qmul(n0, n1, n2, n3, q0, q1, q2, q3)
                norm = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
                q0, q1, q2, q3 = q0 / norm, q1 / norm, q2 / norm, q3 / norm
                k += 2
            out_q[b, o, 0], out_q[b, o, 1], out_q[b, o, 2], out_q[b, o, 3] = q0, q1, q2, q3
            out_v[b, o, 0], out_v[b, o, 1], out_v[b, o, 2] = ve, vn, vu
            out_p[b, o, 0], out_p[b, o, 1], out_p[b, o, 2] = lat, lon, h
        quat[b, 0], quat[b, 1], quat[b, 2], quat[b, 3] = q0, q1, q2, q3
        vel[b, 0], vel[b, 1], vel[b, 2] = ve, vn, vu
        pos[b, 0], pos[b, 1], pos[b, 2] = lat, lon, h


def dcm_to_quaternion(c: torch.Tensor) -> torch.Tensor:
    """(…, 3, 3) rotation matrices → (…, 4) unit quaternions [q0, q1, q2, q3], q0 ≥ 0
    (Shepperd's method: the largest of the four candidates, no loss of precision)."""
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
    """(…, 4) unit quaternions → (…, 3, 3) C(q) (vector rotation, C v = q ⊗ v ⊗ q*)."""
    q0, q1, q2, q3 = q.unbind(-1)
    return torch.stack([
        torch.stack([q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 - q0 * q3),
                     2 * (q1 * q3 + q0 * q2)], -1),
        torch.stack([2 * (q1 * q2 + q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3,
                     2 * (q2 * q3 - q0 * q1)], -1),
        torch.stack([2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1),
                     q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3], -1)], -2)


def attitude_error(c_computed: torch.Tensor, c_true: torch.Tensor) -> torch.Tensor:
    """φ (…, 3) rad with C_computed = (I − φ×) C_true (the phi-angle convention of the error
    model): φ× is the antisymmetric part of I − C_computed C_trueᵀ."""
    a = -(c_computed @ c_true.transpose(-1, -2))
    return 0.5 * torch.stack([a[..., 2, 1] - a[..., 1, 2], a[..., 0, 2] - a[..., 2, 0],
                              a[..., 1, 0] - a[..., 0, 1]], -1)


class StrapdownSystem:
    """B strapdown solutions of one system, advanced chunk by chunk.

    ``start(c_sn, v, pos)`` sets the initial solution (B, …); ``run(dtheta, dv, bias,
    steps_per_out)`` advances it and returns (C_s^n (B, n_out, 3, 3), v (B, n_out, 3),
    pos (B, n_out, 3)) at the end of every output step.
    """

    def __init__(self, batch: int, dt_s: float, vertical_period_s: float):
        self.B, self.dt = batch, float(dt_s)
        k1, wv2 = vertical_damping_gains(vertical_period_s)
        self.k1, self.k2 = k1, wv2 + earth.FREE_AIR_GRADIENT
        self.quat = self.vel = self.pos = None

    def start(self, c_sn, v, pos):
        f64 = lambda t: np.ascontiguousarray(  # noqa: E731
            torch.as_tensor(t, dtype=torch.float64).expand(self.B, *t.shape[-1:]).numpy()) \
            if t.dim() == 2 else None
        self.quat = np.ascontiguousarray(dcm_to_quaternion(
            torch.as_tensor(c_sn, dtype=torch.float64)).expand(self.B, 4).numpy())
        self.vel, self.pos = f64(torch.as_tensor(v)), f64(torch.as_tensor(pos))

    def run(self, dtheta, dv, bias, steps_per_out: int, h_gauge, noise=None):
        """``h_gauge`` (n/2,) or a number: the depth gauge's height at this IMU (m) at the
        middle of every two-sample update."""
        n_out = bias.shape[1]
        h_gauge = np.ascontiguousarray(np.broadcast_to(np.asarray(h_gauge, np.float64),
                                                       (dtheta.shape[0] // 2,)))
        if dtheta.shape[0] != n_out * steps_per_out or steps_per_out % 2:
            raise ValueError("strapdown: need n_out·steps_per_out increments, steps_per_out even")
        noise = np.zeros((self.B, 0, 6)) if noise is None else np.ascontiguousarray(noise, np.float64)
        out_q = np.empty((self.B, n_out, 4))
        out_v = np.empty((self.B, n_out, 3))
        out_p = np.empty((self.B, n_out, 3))
        mechanise(np.ascontiguousarray(dtheta, np.float64), np.ascontiguousarray(dv, np.float64),
                  np.ascontiguousarray(bias, np.float64), noise, int(steps_per_out), self.dt,
                  h_gauge, self.k1, self.k2, self.quat, self.vel, self.pos, out_q, out_v, out_p)
        q = torch.from_numpy(out_q)
        return quaternion_to_dcm(q), torch.from_numpy(out_v), torch.from_numpy(out_p)
