"""Ideal IMU samples along the true motion: what error-free sensors of each system output.

System k's IMU frame s_k is carried by the ship (C_b^n, from :class:`ShipMotion`), mounted
on the base with M_k and turned by its gimbals (C_s^b(t − offset_k), from
:class:`RotationScheme`)::

    C_s^n(t) = C_b^n(t) M_k C_s^b(t − offset_k)
    ω_is^s   = C_n^s (ω_ie^n + ω_en^n) + (M_k C_s^b)ᵀ ω_nb^b + ω_bs^s      (gyros)
    f^s      = C_n^s f^n                                                  (accelerometers)

The samples are increments over each IMU interval [t_j, t_j + dt], as an integrating IMU
delivers them: Δθ_j = ∫ ω_is^s dt and Δv_j = ∫ f^s dt in the (moving) sensor axes, by
3-point Gauss-Legendre quadrature, exact for motions that are polynomials of degree 5
over an interval (the sway has periods of seconds, the interval is 10 ms).  Gimbal flips
start and stop on whole seconds, so no rate discontinuity falls inside an interval at the
usual IMU rates.  System 1's IMU sits at the ship's reference point (the centre of the
sway); system 2's may sit at a lever arm r^b from it (``lever_b`` of :func:`rates_and_forces`).
"""

from __future__ import annotations

import numpy as np
import torch

from ..model import earth
from ..model.attitude import skew
from ..model.batched import matmul, matvec
from ..model.trajectory import sample_blocks

_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(3)


def imu_to_nav(motion, rotation, offset_s: float, mounting: torch.Tensor, t_s: torch.Tensor,
               nav=None) -> torch.Tensor:
    """True C_s^n of one system at times ``t_s``: C_b^n(t) M_k C_s^b(t − offset_k).

    Parameters
    ----------
    motion : ShipMotion
        The ship's true motion.
    rotation : RotationScheme
        The gimbal scheme.
    offset_s : float
        The system's start offset (s): its gimbals run at ``t_s - offset_s``.
    mounting : (3, 3) float64
        M_k = C_{s0}^b, the system's base relative to b.
    t_s : (T,) float64
        Times since the start of navigation (s).
    nav : dict, optional
        ``motion.sample(t_s)``, if already computed.

    Returns
    -------
    (T, 3, 3) float64: C_s^n.
    """
    nav = motion.sample(t_s) if nav is None else nav
    return nav["c_bn"] @ mounting.to(t_s) @ rotation.imu_to_body(t_s - offset_s)


def imu_kinematics(c_ns, c_sb, w_nb_b, w_bs_s, lat, h, v, vdot=None, theta_dot=None):
    """ω_is^s and f^s of an ideal IMU from its own point's navigation state: the formula of
    both the reference point and a lever-arm point (the module's equations)::

        ω_is^s = C_n^s (ω_ie^n + ω_en^n) + (M C_s^b)ᵀ ω_nb^b + ω_bs^s − C_n^s θ̇
        f^s    = C_n^s (f^n + v̇),   f^n = (2 ω_ie^n + ω_en^n) × v − g^n

    with ω_ie^n, ω_en^n and g^n at the point's own L, h and v.  The terms that vanish at the
    reference point (θ̇, the frame rotation between the reference point's ENU frame and the
    point's; v̇, the ship's velocity being constant) are left out there rather than added
    as zeros, and the products are :func:`~drinsgen.model.batched.matvec`'s (a fixed order):
    at the reference point these are the bits of :meth:`ShipMotion.sample`'s ``f`` rotated,
    as the datasets have always had them.

    Parameters
    ----------
    c_ns : (T, 3, 3) float64
        C_n^s, the point's navigation frame to IMU axes.
    c_sb : (T, 3, 3) float64
        M C_s^b, IMU axes to body.
    w_nb_b : (T, 3) float64
        ω_nb^b, the body's rate w.r.t. the reference point's n, body axes (rad/s).
    w_bs_s : (T, 3) float64
        ω_bs^s, the gimbals' rate, IMU axes (rad/s).
    lat : (T,) float64
        The point's latitude L (rad).
    h : (T,) float64
        Its height (m).
    v : (T, 3) float64
        Its velocity, ENU (m/s).
    vdot : (T, 3) float64, optional
        v̇ (m/s²); None: zero.
    theta_dot : (T, 3) float64, optional
        θ̇ (rad/s), C_nr^np = I − θ×; None: zero (the reference point).

    Returns
    -------
    w : (T, 3) float64
        ω_is^s, IMU axes (rad/s).
    f : (T, 3) float64
        f^s, IMU axes (m/s²).
    """
    w_ie = earth.earth_rate_enu(lat)
    w_en = earth.transport_rate_enu(lat, h, v)
    w = matvec(c_ns, w_ie + w_en) + matvec(c_sb.transpose(-1, -2), w_nb_b)
    w = w + w_bs_s
    if theta_dot is not None:
        w = w - matvec(c_ns, theta_dot)
    g = earth.gravity(lat, h)
    f_n = matvec(skew(2 * w_ie + w_en), v) + torch.stack([torch.zeros_like(g), torch.zeros_like(g), g], -1)
    if vdot is not None:
        f_n = f_n + vdot
    return w, matvec(c_ns, f_n)


def rates_and_forces(motion, rotation, offset_s: float, mounting: torch.Tensor, t_s: torch.Tensor,
                     lever_b=None):
    """ω_is^s and f^s of one system's ideal IMU at times ``t_s``, at the reference point or,
    with ``lever_b``, at a lever arm from it (:func:`imu_kinematics`).

    At a lever arm the IMU's point has its own L, h, v and v̇ (:func:`point_truth`) and its
    own ENU frame, C_s^np = (I − θ×) C_b^n M C_s^b (:func:`lever_arm_attitude`), whose
    rotation θ̇ the IMU senses: ω_np,s^s = (M C_s^b)ᵀ ω_nb^b + ω_bs^s − C_np^s θ̇.

    Parameters
    ----------
    motion : ShipMotion
        The ship's true motion.
    rotation : RotationScheme
        The gimbal scheme.
    offset_s : float
        The system's start offset (s): its gimbals run at ``t_s - offset_s``.
    mounting : (3, 3) float64
        M_k = C_{s0}^b, the system's base relative to b.
    t_s : (T,) float64
        Times since the start of navigation (s).
    lever_b : (3,) float, optional
        The IMU's lever arm r^b from the reference point, body axes (m); None or zero: at
        the reference point.

    Returns
    -------
    w : (T, 3) float64
        ω_is^s, IMU axes (rad/s).
    f : (T, 3) float64
        f^s, IMU axes (m/s²).
    """
    w_bs_s = rotation.rate_in_imu(t_s - offset_s)
    if lever_b is not None and bool(torch.as_tensor(lever_b).any()):
        lever = torch.as_tensor(lever_b, dtype=torch.float64)
        c_sn, c_sb, p = lever_arm_attitude(motion, rotation, offset_s, mounting, lever, t_s)
        return imu_kinematics(c_sn.transpose(-1, -2), c_sb, p["nav"]["w_nb_b"], w_bs_s, p["lat"], p["h"],
                              p["v"], p["vdot"], p["theta_dot"])
    blocks = sample_blocks(t_s.shape[0])
    if len(blocks) > 1:
        # a function of each sample time alone: in blocks, the same bits with the
        # temporaries in the cores' caches (as :meth:`ShipMotion.sample`)
        parts = [rates_and_forces(motion, rotation, offset_s, mounting, t_s[b]) for b in blocks]
        return torch.cat([p[0] for p in parts]), torch.cat([p[1] for p in parts])
    nav = motion.sample(t_s)
    c_sb = matmul(mounting.to(t_s), rotation.imu_to_body(t_s - offset_s))
    c_ns = matmul(nav["c_bn"], c_sb).transpose(-1, -2)
    return imu_kinematics(c_ns, c_sb, nav["w_nb_b"], w_bs_s, nav["lat"], nav["h"], nav["v"])


def increments(motion, rotation, offset_s: float, mounting: torch.Tensor, t0_s: float,
               n: int, dt_s: float, lever_b=None):
    """Ideal increments over [t0 + j dt, t0 + (j+1) dt], j = 0 … n−1, of an IMU at the
    reference point or, with ``lever_b``, away from it (3-point Gauss-Legendre).

    Parameters
    ----------
    motion : ShipMotion
        The ship's true motion.
    rotation : RotationScheme
        The gimbal scheme.
    offset_s : float
        The system's start offset (s): its gimbals run at ``t_s - offset_s``.
    mounting : (3, 3) float64
        M_k = C_{s0}^b, the system's base relative to b.
    t0_s : float
        Start of the first interval (s since the start of navigation).
    n : int
        Number of intervals.
    dt_s : float
        IMU interval (s).
    lever_b : (3,) float, optional
        The IMU's lever arm r^b from the reference point, body axes (m); None or zero:
        at the reference point.

    Returns
    -------
    dtheta : (n, 3) float64
        Δθ_j = ∫ ω_is^s dt (rad).
    dv : (n, 3) float64
        Δv_j = ∫ f^s dt (m/s).
    """
    starts = t0_s + dt_s * torch.arange(n, dtype=torch.float64)
    nodes = torch.from_numpy(0.5 * (_NODES + 1.0))
    t = (starts.unsqueeze(1) + dt_s * nodes.unsqueeze(0)).reshape(-1)
    w, f = rates_and_forces(motion, rotation, offset_s, mounting, t, lever_b)
    weights = torch.from_numpy(0.5 * _WEIGHTS).view(1, 3, 1) * dt_s
    return (w.view(n, 3, 3) * weights).sum(1), (f.view(n, 3, 3) * weights).sum(1)


def _d1(f, step: float):
    """Fourth-order central first derivative from samples at offsets −2…2 steps (axis 0)."""
    return (f[0] - 8.0 * f[1] + 8.0 * f[3] - f[4]) / (12.0 * step)


#: time step (s) of the numerical derivatives of the lever-arm point's motion: the motion is
#: smooth (sway periods of seconds; the gimbals do not move the point), so a long step keeps
#: rounding negligible (≈ 10⁻⁸ m/s, 0.02 µg) at a truncation error of ≈ 10⁻⁸ m/s²
LEVER_STEP_S = 0.05


def _point_position(motion, lever_b: torch.Tensor, t_s: torch.Tensor):
    """Geodetic position of the point at ``lever_b`` (body axes, m) from the reference point,
    to first order in |r|/R (this defines the point's truth): (L, λ, h, nav of the reference)."""
    nav = motion.sample(t_s)
    d = (nav["c_bn"] @ lever_b.to(t_s).unsqueeze(-1)).squeeze(-1)
    r_mh, r_nh = earth.radii(nav["lat"], nav["h"])
    lat = nav["lat"] + d[..., 1] / r_mh
    lon = nav["lon"] + d[..., 0] / (r_nh * torch.cos(nav["lat"]))
    return lat, lon, nav["h"] + d[..., 2], nav


def point_truth(motion, lever_b: torch.Tensor, t_s: torch.Tensor):
    """Navigation truth of a point fixed to the ship at ``lever_b`` (body axes, m) from the
    reference point, at times ``t_s`` (T,): a dict with ``lat``, ``lon``, ``h``, ``v`` (ENU at
    the point, the derivative of its position), ``vdot``, ``theta`` (the small rotation
    from the reference point's ENU frame to the point's: C_nr^np = I − θ×), ``theta_dot``
    and ``nav`` (the reference point's :meth:`ShipMotion.sample`).

    Parameters
    ----------
    motion : ShipMotion
        The ship's true motion.
    lever_b : (3,) float64
        The point's lever arm r^b, body axes (m).
    t_s : (T,) float64
        Times since the start of navigation (s).

    Returns
    -------
    dict of float64 tensors:
        ``lat``, ``lon`` : (T,) rad; ``h`` : (T,) m;
        ``v`` : (T, 3) m/s ENU; ``vdot`` : (T, 3) m/s²;
        ``theta`` : (T, 3) rad; ``theta_dot`` : (T, 3) rad/s;
        ``nav`` : dict of (T, …), the reference point's.
    """
    step = LEVER_STEP_S
    offs = torch.arange(-4, 5, dtype=torch.float64) * step
    tt = (t_s.unsqueeze(0) + offs.unsqueeze(1)).reshape(-1)
    lat, lon, h, nav_all = _point_position(motion, lever_b, tt)
    lat, lon, h = (a.view(9, -1) for a in (lat, lon, h))
    lat_ref, lon_ref = nav_all["lat"].view(9, -1), nav_all["lon"].view(9, -1)
    r_mh, r_nh = earth.radii(lat, h)
    # velocity at the 5 central offsets (−2…2), each from a 5-point stencil of positions
    v = torch.stack([torch.stack([r_nh[k] * torch.cos(lat[k]) * _d1(lon[k - 2:k + 3], step),
                                  r_mh[k] * _d1(lat[k - 2:k + 3], step),
                                  _d1(h[k - 2:k + 3], step)], -1) for k in range(2, 7)])
    dlat, dlon = lat - lat_ref, lon - lon_ref
    theta = torch.stack([-dlat, dlon * torch.cos(lat_ref), dlon * torch.sin(lat_ref)], -1)
    nav = {k: val.view(9, -1, *val.shape[1:])[4] for k, val in nav_all.items()}
    return {"lat": lat[4], "lon": lon[4], "h": h[4], "v": v[2], "vdot": _d1(v, step),
            "theta": theta[4], "theta_dot": _d1(theta[2:7], step), "nav": nav}


def lever_arm_attitude(motion, rotation, offset_s: float, mounting: torch.Tensor,
                       lever_b: torch.Tensor, t_s: torch.Tensor):
    """The attitude of an IMU at ``lever_b`` in its own point's ENU frame,
    C_s^np = (I − θ×) C_b^n M C_s^b.

    Parameters
    ----------
    motion : ShipMotion
        The ship's true motion.
    rotation : RotationScheme
        The gimbal scheme.
    offset_s : float
        The system's start offset (s): its gimbals run at ``t_s - offset_s``.
    mounting : (3, 3) float64
        M_k = C_{s0}^b, the system's base relative to b.
    lever_b : (3,) float64
        The IMU's lever arm r^b from the reference point, body axes (m).
    t_s : (T,) float64
        Times since the start of navigation (s).

    Returns
    -------
    c_sn : (T, 3, 3) float64
        C_s^np.
    c_sb : (T, 3, 3) float64
        M C_s^b.
    p : dict
        :func:`point_truth` at ``t_s``.
    """
    p = point_truth(motion, lever_b, t_s)
    c_sb = matmul(mounting.to(t_s), rotation.imu_to_body(t_s - offset_s))
    c_nr_np = torch.eye(3, dtype=torch.float64) - skew(p["theta"])
    return c_nr_np @ p["nav"]["c_bn"] @ c_sb, c_sb, p


def gauge_heights(motion, lever_b, t0_s: float, n_updates: int, update_s: float):
    """True height of the IMU at ``lever_b`` (or of the reference point, None) at the middle
    of each update interval: what a depth gauge beside that IMU reads.

    Parameters
    ----------
    motion : ShipMotion
        The ship's true motion.
    lever_b : (3,) float or None
        The IMU's lever arm r^b, body axes (m); None: the reference point.
    t0_s : float
        Start of the first update interval (s since the start of navigation).
    n_updates : int
        Number of intervals.
    update_s : float
        Length of an interval (s).

    Returns
    -------
    (n_updates,) float64: heights at t0 + (j + ½) update_s (m).
    """
    t = t0_s + update_s * (torch.arange(n_updates, dtype=torch.float64) + 0.5)
    if lever_b is None:
        return motion.sample(t)["h"]
    return _point_position(motion, torch.as_tensor(lever_b, dtype=torch.float64), t)[2]


__all__ = ["imu_to_nav", "imu_kinematics", "rates_and_forces", "increments", "lever_arm_attitude", "gauge_heights"]
