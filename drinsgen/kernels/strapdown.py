"""The strapdown mechanisation, compiled: B solutions of one system from IMU increments.

The equations are those of :mod:`drinsgen.truth.mechanisation`, which calls this kernel.
The kernel runs each trajectory sequentially in its own thread (a strapdown recursion has
no parallelism in time worth the trouble at 100 Hz: a step is ~300 flops), the batch in
parallel; the sensors' errors (bias per output step, optional white noise per sample) are
added inside, so the ideal increments are computed once and shared by the batch.
"""

from __future__ import annotations

import math

from numba import prange

from ..model import earth
from .compiler import helper, kernel  # first: the code generator's settings

_A, _E2, _W = earth.A, earth.E2, earth.OMEGA_IE
_GE, _GK, _FREE_AIR = earth.GRAVITY_EQUATOR, earth.SOMIGLIANA_K, earth.FREE_AIR_GRADIENT


@helper()
def _qmul(a0, a1, a2, a3, b0, b1, b2, b3):
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


@helper()
def _rv2q(x, y, z):
    """Unit quaternion of the rotation vector (x, y, z) (series below 1e-8 rad)."""
    a2 = x * x + y * y + z * z
    if a2 < 1e-16:
        c, s = 1.0 - a2 / 8.0, 0.5 - a2 / 48.0
    else:
        a = math.sqrt(a2)
        c, s = math.cos(0.5 * a), math.sin(0.5 * a) / a
    return c, s * x, s * y, s * z


@helper()
def _rotate(q0, q1, q2, q3, x, y, z):
    """C(q) v for the unit quaternion q."""
    c00 = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    c11 = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
    c22 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    c01, c10 = 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q2 + q0 * q3)
    c02, c20 = 2 * (q1 * q3 + q0 * q2), 2 * (q1 * q3 - q0 * q2)
    c12, c21 = 2 * (q2 * q3 - q0 * q1), 2 * (q2 * q3 + q0 * q1)
    return (c00 * x + c01 * y + c02 * z, c10 * x + c11 * y + c12 * z, c20 * x + c21 * y + c22 * z)


@kernel(parallel=True)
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


__all__ = ["mechanise"]
