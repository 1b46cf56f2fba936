"""WGS-84 Earth model: radii of curvature, normal gravity, Earth and transport rates.

All functions are batched: latitude ``lat`` (rad), height ``h`` (m) and velocity
``v_enu`` (m/s, last dimension E, N, U) may carry any leading shape.
References: Titterton & Weston, *Strapdown Inertial Navigation Technology*, 2nd ed.,
§3.7 (radii, rates) and eq. 3.89-3.91 (Somigliana gravity); NIMA TR8350.2 (WGS-84).
"""

import math

import torch

A = 6378137.0  # m, semi-major axis
FLATTENING = 1.0 / 298.257223563
E2 = FLATTENING * (2.0 - FLATTENING)  # first eccentricity squared
OMEGA_IE = 7.2921151467e-5  # rad/s, Earth rotation rate
# Somigliana normal gravity on the ellipsoid: g = GE (1 + K sin²L) / sqrt(1 - e² sin²L)
GRAVITY_EQUATOR = 9.7803253359
SOMIGLIANA_K = 0.00193185265241
FREE_AIR_GRADIENT = 3.086e-6  # 1/s², dg/dh (positive number; gravity falls with height)



def radii(lat: torch.Tensor, h: torch.Tensor | float = 0.0):
    """Meridian and transverse radii of curvature plus height, ``(R_M + h, R_N + h)`` in m.

    Parameters
    ----------
    lat : (…) float
        Geodetic latitude L (rad).
    h : (…) float or float, default 0
        Height above the ellipsoid (m), broadcast against ``lat``.

    Returns
    -------
    r_mh, r_nh : (…) float
        R_M + h and R_N + h (m), with R_N = a / √(1 − e² sin²L) and
        R_M = R_N (1 − e²) / (1 − e² sin²L).
    """
    s2 = torch.sin(lat) ** 2
    w = 1.0 - E2 * s2
    r_n = A / torch.sqrt(w)
    r_m = r_n * (1.0 - E2) / w
    return r_m + h, r_n + h


def gravity(lat: torch.Tensor, h: torch.Tensor | float = 0.0) -> torch.Tensor:
    """Magnitude of normal gravity (m/s²) at latitude ``lat`` and height ``h``.

    Somigliana's formula on the ellipsoid (Titterton & Weston eq. 3.89-3.91),
    g = g_e (1 + k sin²L) / √(1 − e² sin²L), less the free-air gradient times ``h``.

    Parameters
    ----------
    lat : (…) float
        Geodetic latitude L (rad).
    h : (…) float or float, default 0
        Height above the ellipsoid (m).

    Returns
    -------
    (…) float: g (m/s², positive).
    """
    s2 = torch.sin(lat) ** 2
    g0 = GRAVITY_EQUATOR * (1.0 + SOMIGLIANA_K * s2) / torch.sqrt(1.0 - E2 * s2)
    return g0 - FREE_AIR_GRADIENT * h


def earth_rate_enu(lat: torch.Tensor) -> torch.Tensor:
    """ω_ie^n = [0, Ω cos L, Ω sin L] (rad/s), shape ``lat.shape + (3,)``.

    Parameters
    ----------
    lat : (…) float
        Geodetic latitude L (rad).

    Returns
    -------
    (…, 3) float: the Earth rate in ENU axes (rad/s).
    """
    z = torch.zeros_like(lat)
    return torch.stack([z, OMEGA_IE * torch.cos(lat), OMEGA_IE * torch.sin(lat)], dim=-1)


def transport_rate_enu(lat: torch.Tensor, h, v_enu: torch.Tensor) -> torch.Tensor:
    """ω_en^n = [-v_N/(R_M+h), v_E/(R_N+h), v_E tan L/(R_N+h)] (rad/s).

    Parameters
    ----------
    lat : (…) float
        Geodetic latitude L (rad).
    h : (…) float or float
        Height above the ellipsoid (m).
    v_enu : (…, 3) float
        Velocity over the ground [v_E, v_N, v_U] (m/s).

    Returns
    -------
    (…, 3) float: the transport rate in ENU axes (rad/s).
    """
    r_mh, r_nh = radii(lat, h)
    ve, vn = v_enu[..., 0], v_enu[..., 1]
    return torch.stack([-vn / r_mh, ve / r_nh, ve * torch.tan(lat) / r_nh], dim=-1)


def schuler_period_s(lat: float, h: float = 0.0) -> float:
    """Schuler period 2π √(R/g) with R = √(R_M R_N) (Titterton & Weston §12.3): ≈ 84.4 min.

    Parameters
    ----------
    lat : float
        Geodetic latitude (rad).
    h : float, default 0
        Height above the ellipsoid (m).

    Returns
    -------
    float: the period (s).
    """
    lat_t = torch.tensor(lat, dtype=torch.float64)
    r_m, r_n = radii(lat_t, h)
    return float(2.0 * math.pi * torch.sqrt(torch.sqrt(r_m * r_n) / gravity(lat_t, h)))


__all__ = ["A", "E2", "OMEGA_IE", "GRAVITY_EQUATOR", "SOMIGLIANA_K", "FREE_AIR_GRADIENT", "radii",
           "gravity", "earth_rate_enu", "transport_rate_enu", "schuler_period_s"]
