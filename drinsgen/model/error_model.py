"""The 15-state phi-angle error model of one INS and the joint 30-state model.

State of system k: ``[φ_E, φ_N, φ_U, δv_E, δv_N, δv_U, δL, δλ, δh,
ε_x, ε_y, ε_z, ∇_x, ∇_y, ∇_z]`` in rad, m/s, rad, rad, m, rad/s (IMU frame), m/s² (IMU frame).

Continuous model (ENU, Titterton & Weston ch. 12; PSINS ``etm``)::

    φ̇  = -ω_in×φ + Mav δv + Map δp - C_s^n(t) ε
    δv̇ = f^n×φ + Mvv δv + Mvp δp + C_s^n(t) ∇
    δṗ = Mpv δv + Mpp δp

The inertial vertical channel is unstable (time constant ≈ √(R/2g) ≈ 570 s); marine
systems damp it with a depth gauge.  We model the classical second-order damping loop
``δḣ += -k1 δh``, ``δv̇_U += -k2 δh`` with ``k1 = 2ζω_v``, ``k2 = ω_v² + 2g/R`` so the height
error obeys ``s² + k1 s + ω_v² = 0`` (ζ = 0.707, period ``2π/ω_v`` in config).

Joint model: ``F = blkdiag(F_1, F_2)``; the two systems couple only through the observation.

Discretisation over a step [t_k, t_k + dt]: the navigation block ``A`` (9×9) varies slowly
and is evaluated at mid-step; the bias input ``B(t) = [[-C_s^n], [C_s^n], [0]]`` turns fast
during a flip (10°/s) and is replaced by its mean over the step, computed with an
``n_sub``-point midpoint rule.  Then, with ``F̄ = [[A, B̄], [0, 0]]``,
``Φ = I + F̄ dt + F̄² dt²/2``: ``Φ_AA = I + A dt + A² dt²/2``, ``Φ_AB = B̄ dt + A B̄ dt²/2``.
The error of this scheme is measured by the step-halving test.
"""

from __future__ import annotations

import math

import torch

from . import earth
from .attitude import skew
from .batched import matmul

N_NAV = 9
N_SYS = 15
N_JOINT = 30
STATE_NAMES_SYSTEM = ("phi_E", "phi_N", "phi_U", "dv_E", "dv_N", "dv_U", "dL", "dlon", "dh",
                      "eps_x", "eps_y", "eps_z", "nabla_x", "nabla_y", "nabla_z")
STATE_NAMES = tuple(f"{n}{k}" for k in (1, 2) for n in STATE_NAMES_SYSTEM)


def gravity_latitude_derivative(lat: torch.Tensor) -> torch.Tensor:
    """dg/dL of Somigliana's normal gravity (m/s² per rad).

    Parameters
    ----------
    lat : (…) float
        Geodetic latitude L (rad).

    Returns
    -------
    (…) float: dg/dL on the ellipsoid (m/s²/rad).
    """
    s, c = torch.sin(lat), torch.cos(lat)
    w = 1.0 - earth.E2 * s * s
    k = earth.SOMIGLIANA_K
    return earth.GRAVITY_EQUATOR * (2 * k * s * c / torch.sqrt(w)
                                    + (1 + k * s * s) * earth.E2 * s * c / w ** 1.5)


def vertical_damping_gains(period_s: float, damping_ratio: float = 0.707):
    """(k1, ω_v²) of the depth-gauge damping loop.

    Parameters
    ----------
    period_s : float
        Natural period 2π/ω_v of the damped height error (s).
    damping_ratio : float, default 0.707
        ζ.

    Returns
    -------
    k1 : float
        2ζω_v (1/s).
    wv2 : float
        ω_v² (1/s²); the loop's k2 is ω_v² + 2g/R.
    """
    w = 2.0 * math.pi / period_s
    return 2.0 * damping_ratio * w, w * w


def navigation_matrix(nav: dict, vertical_period_s: float = 100.0) -> torch.Tensor:
    """Continuous-time A for the φ, δv, δp block from the navigation state.

    Parameters
    ----------
    nav : dict of tensors
        ``lat`` (…) rad, ``h`` (…) m, ``v`` (…, 3) m/s ENU and ``f`` (…, 3) m/s² ENU, as from
        :meth:`drinsgen.model.trajectory.ShipMotion.sample` (other keys are ignored).
    vertical_period_s : float, default 100
        Period of the depth-gauge damping loop (s), see :func:`vertical_damping_gains`.

    Returns
    -------
    (…, 9, 9) in ``nav["lat"]``'s dtype: A acting on [φ_E, φ_N, φ_U (rad), δv_E, δv_N, δv_U
    (m/s), δL, δλ (rad), δh (m)], SI (1/s and the ratios of those units).
    """
    lat, h, v, f = nav["lat"], nav["h"], nav["v"], nav["f"]
    r_mh, r_nh = earth.radii(lat, h)
    tl, secl = torch.tan(lat), 1.0 / torch.cos(lat)
    ve, vn = v[..., 0], v[..., 1]
    w_ie = earth.earth_rate_enu(lat)
    w_en = earth.transport_rate_enu(lat, h, v)
    z = torch.zeros_like(lat)

    def mat(rows):
        return torch.stack([torch.stack(r, -1) for r in rows], -2)

    mp1 = mat([[z, z, z], [-w_ie[..., 2], z, z], [w_ie[..., 1], z, z]])
    mp2 = mat([[z, z, vn / r_mh ** 2], [z, z, -ve / r_nh ** 2],
               [ve * secl * secl / r_nh, z, -ve * tl / r_nh ** 2]])
    a_vn = skew(v)
    maa = skew(-(w_ie + w_en))
    mav = mat([[z, -1 / r_mh, z], [1 / r_nh, z, z], [tl / r_nh, z, z]])
    map_ = mp1 + mp2
    mva = skew(f)
    mvv = matmul(a_vn, mav) - skew(2 * w_ie + w_en)
    mvp = matmul(a_vn, mp1 + map_)
    k1, wv2 = vertical_damping_gains(vertical_period_s)
    mvp = mvp.clone()
    mvp[..., 2, 0] -= gravity_latitude_derivative(lat)
    # +2g/R (free-air gradient) from gravity, minus the damping gain k2 = ω_v² + 2g/R
    mvp[..., 2, 2] += earth.FREE_AIR_GRADIENT - (wv2 + earth.FREE_AIR_GRADIENT)
    mpv = mat([[z, 1 / r_mh, z], [secl / r_nh, z, z], [z, z, z + 1]])
    mpp = mat([[z, z, -vn / r_mh ** 2], [ve * secl * tl / r_nh, z, -ve * secl / r_nh ** 2],
               [z, z, z - k1]])
    zero = torch.zeros_like(maa)
    return torch.cat([torch.cat([maa, mav, map_], -1),
                      torch.cat([mva, mvv, mvp], -1),
                      torch.cat([zero, mpv, mpp], -1)], -2)


def system_transition(a: torch.Tensor, c_sn_mean: torch.Tensor, dt_s: float) -> torch.Tensor:
    """Discrete Φ of one system from A and the step-mean C_s^n.

    Φ_AA = I + A dt + A² dt²/2, Φ_AB = B̄ dt + A B̄ dt²/2 with B̄ = [[-C̄_s^n], [C̄_s^n], [0]],
    and constant biases (identity block).

    Parameters
    ----------
    a : (…, 9, 9) float
        Navigation matrix A (:func:`navigation_matrix`), SI.
    c_sn_mean : (…, 3, 3) float
        The mean of C_s^n over the step.
    dt_s : float
        Step length (s).

    Returns
    -------
    (…, 15, 15) in ``a.dtype``: Φ from t_k to t_k + dt, SI, in the 15-state order.
    """
    shape = a.shape[:-2]
    eye9 = torch.eye(N_NAV, dtype=a.dtype, device=a.device)
    b = torch.zeros(*shape, N_NAV, 6, dtype=a.dtype, device=a.device)
    b[..., 0:3, 0:3] = -c_sn_mean
    b[..., 3:6, 3:6] = c_sn_mean
    a_dt = a * dt_s
    phi_aa = eye9 + a_dt + 0.5 * matmul(a_dt, a_dt)
    phi_ab = b * dt_s + 0.5 * dt_s * matmul(a_dt, b)
    phi = torch.zeros(*shape, N_SYS, N_SYS, dtype=a.dtype, device=a.device)
    phi[..., :N_NAV, :N_NAV] = phi_aa
    phi[..., :N_NAV, N_NAV:] = phi_ab
    phi[..., N_NAV:, N_NAV:] = torch.eye(6, dtype=a.dtype, device=a.device)
    return phi


def joint_transition(phi1: torch.Tensor, phi2: torch.Tensor) -> torch.Tensor:
    """Φ = blkdiag(Φ_1, Φ_2).

    Parameters
    ----------
    phi1, phi2 : (…, 15, 15) float
        The two systems' transitions (:func:`system_transition`).

    Returns
    -------
    (…, 30, 30) in ``phi1.dtype``: the joint transition.
    """
    shape = phi1.shape[:-2]
    phi = torch.zeros(*shape, N_JOINT, N_JOINT, dtype=phi1.dtype, device=phi1.device)
    phi[..., :N_SYS, :N_SYS] = phi1
    phi[..., N_SYS:, N_SYS:] = phi2
    return phi


def joint_transitions(a: torch.Tensor, c_mean: torch.Tensor, dt_s: float) -> torch.Tensor:
    """Φ_k of every step of a chunk: blkdiag(Φ_1, Φ_2) with each system's Φ from the shared
    A and its own step-mean C_s^n (:func:`system_transition`, :func:`joint_transition`).
    The reference of the compiled kernel :mod:`drinsgen.kernels.transition`, which gives its
    bits; which of the two forms a run's Φ is chosen once (:mod:`drinsgen.implementation`).

    Parameters
    ----------
    a : (n, 9, 9) float
        Navigation matrix A at each step's middle (:func:`navigation_matrix`), SI.
    c_mean : (2, n, 3, 3) float
        Each system's C_s^n averaged over each step.
    dt_s : float
        Step length (s).

    Returns
    -------
    (n, 30, 30) in ``a.dtype``: Φ_k from t_k to t_k + dt, SI, in the joint 30-state order.
    """
    return joint_transition(system_transition(a, c_mean[0], dt_s),
                            system_transition(a, c_mean[1], dt_s))


def per_system(per_sensor: torch.Tensor) -> torch.Tensor:
    """(…, 12) in sensor order [g1, g2, a1, a2] → (…, 2, 6) [system, (ε, ∇)].

    Parameters
    ----------
    per_sensor : (…, 12)
        One value per sensor, in the order of :mod:`drinsgen.model.sensors`.

    Returns
    -------
    (…, 2, 6): per system, [ε_x, ε_y, ε_z, ∇_x, ∇_y, ∇_z].
    """
    g1, g2, a1, a2 = per_sensor.split(3, -1)
    return torch.stack([torch.cat([g1, a1], -1), torch.cat([g2, a2], -1)], -2)


def joint_state(nav: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """nav (…, 2, 9), bias (…, 2, 6) → joint 30-state (…, 30).

    Parameters
    ----------
    nav : (…, 2, 9)
        Per system [φ, δv, δL, δλ, δh], SI.
    bias : (…, 2, 6)
        Per system [ε, ∇] (:func:`per_system`), SI.

    Returns
    -------
    (…, 30): [nav_1, bias_1, nav_2, bias_2], in the order of :data:`STATE_NAMES`.
    """
    return torch.cat([nav, bias], -1).flatten(-2)


__all__ = ["STATE_NAMES", "vertical_damping_gains", "navigation_matrix", "system_transition",
           "joint_transition", "joint_transitions", "per_system", "joint_state"]
