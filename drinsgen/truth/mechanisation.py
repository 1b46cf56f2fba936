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

g^n = [0, 0, −g(L, h)] is WGS-84 normal gravity (:func:`drinsgen.model.earth.gravity`); the
damping gains k₁, k₂ = ω_v² + 2g/R are those of the error model
(:func:`drinsgen.model.error_model.vertical_damping_gains`), so that linearising this loop gives
exactly the vertical channel of :mod:`drinsgen.model.error_model`.

The recursion runs in the compiled kernel :func:`drinsgen.kernels.strapdown.mechanise`.
"""

from __future__ import annotations

import numpy as np
import torch

from ..kernels.strapdown import mechanise
from ..model import earth
from ..model.error_model import vertical_damping_gains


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
