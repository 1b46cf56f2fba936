"""Error sources of a real pair of DRINS that the paper's (and the filter's) model leaves out.

The filter keeps the paper's nominal 30-state model; these act on the truth only
(:mod:`drinsgen.truth.unmodelled` applies them).  Each is a *group* that
``realism.sources`` switches on; the magnitudes are 1-σ values of random constants drawn
per trajectory unless said otherwise.  Values and their sources: ``docs/error_sources.md``.

Sensor errors, in each IMU's axes s, as an added rate (gyros) or specific force
(accelerometers) over each filter step, from the step's mean input u^s (ω_is^s or f^s):

* ``scale_factor``: δu_i = k_i u_i + a_i |u_i| (symmetric k and asymmetric a, ppm).  A
  symmetric error on a flip axis is the apparent drift k·ω during the flip, and cancels
  over a +180°/−180° pair; the asymmetric one adds a·|ω| on both and does not cancel;
* ``misalignment``: δu = N u, N with zero diagonal and six independent small angles
  (non-orthogonality and misalignment of the triad, arcsec);
* ``thermal``: a warm-up transient b₀ e^{−t/τ_th} left at the start of navigation;
* ``flicker``: 1/f bias noise whose Allan deviation is flat at ``*_flicker_*`` over
  100 s … 10⁵ s, synthesised as a sum of first-order Gauss-Markov processes one half-decade
  apart (:func:`flicker_components`), on a 10 s grid.

Errors of the attitude-difference observation (both systems' ship attitude comes from
their IMU attitude and their encoder angles):

* ``gimbal``: encoder angle bias and quantisation, and non-orthogonality of the two
  gimbal axes (:func:`gimbal_attitude_error`);
* ``flexure``: system 2's base turns against system 1's by β^b = a static residual left by
  calibration + a diurnal (thermal) bending + a wave-induced second-order Gauss-Markov
  flexure (:func:`flexure_ar2`): z_att += C_b^n β^b, and through the lever arm
  z_vel += C_b^n (β̇^b × r^b);
* ``data``: the navigation computer's data: an epoch lost on the bus and the last value
  held (a repeated epoch), and outliers (one component off by ``outlier_sigma`` σ).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from . import libm
from .attitude import axis_rotation
from .batched import matvec
from .limits import require_positive

#: the groups of error sources, in the order ``realism.sources`` lists them
SOURCES = ("scale_factor", "misalignment", "gimbal", "thermal", "flicker", "flexure", "data")
#: flicker: correlation times of the Gauss-Markov components (s), one per half decade
FLICKER_TAUS_S = tuple(10.0 ** (2.0 + 0.5 * j) for j in range(7))
#: flicker: the band over which the Allan deviation is flat at the configured floor (s)
FLICKER_BAND_S = (300.0, 3.0e4)
#: flicker: the grid on which it is simulated and held (s)
FLICKER_STEP_S = 10.0


@dataclass(frozen=True)
class ErrorSources:
    """The unmodelled error sources (``realism`` in the config): which groups are on
    (``sources``) and their sizes.  Nothing is on by default (the paper's scenario)."""

    sources: tuple[str, ...] = ()
    gyro_scale_factor_ppm: float = 5.0
    gyro_scale_asymmetry_ppm: float = 1.0
    acc_scale_factor_ppm: float = 20.0
    acc_scale_asymmetry_ppm: float = 5.0
    gyro_misalignment_arcsec: float = 1.0
    acc_misalignment_arcsec: float = 5.0
    encoder_bias_arcsec: float = 2.0
    encoder_resolution_arcsec: float = 0.62  # 21-bit encoder: 360°/2²¹
    gimbal_nonorthogonality_arcsec: float = 3.0
    gyro_thermal_dph: float = 0.003
    acc_thermal_ug: float = 20.0
    thermal_time_constant_h: float = 2.0
    gyro_flicker_dph: float = 0.003  # Allan-deviation floor
    acc_flicker_ug: float = 20.0
    flexure_static_arcsec: float = 5.0
    flexure_diurnal_arcsec: float = 5.0
    flexure_dynamic_arcsec: float = 2.0  # stationary 1-σ per axis
    flexure_period_s: float = 8.0
    flexure_damping: float = 0.1
    repeat_probability: float = 1e-3  # per epoch
    outlier_probability: float = 1e-4  # per epoch
    outlier_sigma: float = 10.0

    def validate(self) -> None:
        """Check the fields; ``ValueError`` names the offending ``realism.*`` field."""
        # the sources are choices: the schema's enum checks them
        for f in ("gyro_scale_factor_ppm", "gyro_scale_asymmetry_ppm", "acc_scale_factor_ppm",
                  "acc_scale_asymmetry_ppm", "gyro_misalignment_arcsec",
                  "acc_misalignment_arcsec", "encoder_bias_arcsec", "encoder_resolution_arcsec",
                  "gimbal_nonorthogonality_arcsec", "gyro_thermal_dph", "acc_thermal_ug",
                  "gyro_flicker_dph", "acc_flicker_ug", "flexure_static_arcsec",
                  "flexure_diurnal_arcsec", "flexure_dynamic_arcsec", "outlier_sigma"):
            require_positive(f"realism.{f}", getattr(self, f), or_zero=True)
        for f in ("thermal_time_constant_h", "flexure_period_s"):
            require_positive(f"realism.{f}", getattr(self, f))
        if not 0.0 < self.flexure_damping < 1.0:
            raise ValueError(f"realism.flexure_damping: {self.flexure_damping}; allowed: 0 < ζ < 1")
        for f in ("repeat_probability", "outlier_probability"):
            if not 0.0 <= getattr(self, f) < 0.5:
                raise ValueError(f"realism.{f}: {getattr(self, f)}; allowed: 0 <= p < 0.5")

    def on(self, group: str) -> bool:
        """Whether source group ``group`` (one of :data:`SOURCES`) is on."""
        return group in self.sources


# ------------------------------------------------------------------ sensor errors
def scale_factor_error(u: torch.Tensor, k: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """δu_i = k_i u_i + a_i |u_i|: the error of a sensor whose scale factor is 1 + k + a
    for positive and 1 + k − a for negative inputs.

    Parameters
    ----------
    u : (…, 3) the true input, IMU axes (rad/s or m/s²)
    k, a : (…, 3) symmetric and asymmetric scale-factor errors (dimensionless, not ppm)

    Returns
    -------
    (…, 3): δu, the unit of ``u``.
    """
    return k * u + a * u.abs()


def misalignment_matrix(angles: torch.Tensor) -> torch.Tensor:
    """N (…, 3, 3) with zero diagonal from six small angles (…, 6) (rad): the sensing
    axis i of a triad leans towards axis j by N_ij, so δu = N u.  The six are independent
    (misalignment of the triad plus its non-orthogonality; a pure misalignment is the
    antisymmetric part, the non-orthogonality the symmetric one)."""
    z = torch.zeros_like(angles[..., 0])
    rows = [torch.stack([z, angles[..., 0], angles[..., 1]], -1),
            torch.stack([angles[..., 2], z, angles[..., 3]], -1),
            torch.stack([angles[..., 4], angles[..., 5], z], -1)]
    return torch.stack(rows, -2)


def flicker_components(floor: float, taus_s=FLICKER_TAUS_S, band_s=FLICKER_BAND_S) -> np.ndarray:
    """σ of each Gauss-Markov component (``taus_s``) of a bias whose Allan deviation is
    ``floor`` (the geometric mean over ``band_s``) and flat there.

    A first-order Gauss-Markov process of variance σ² and correlation time τ has the
    Allan variance (IEEE Std 952-1997, Annex C)

        σ_A²(T) = (2σ²τ/T) [1 − (τ/2T)(3 − 4e^{−T/τ} + e^{−2T/τ})],

    which peaks near T ≈ 1.9 τ; equal σ one half-decade apart sum to a flat floor (ripple
    a few percent).  Returns (len(taus_s),) in the unit of ``floor``."""
    taus = np.asarray(taus_s, dtype=np.float64)
    grid = libm.geomspace(*band_s, 41)
    unit = allan_variance_gauss_markov(1.0, taus[:, None], grid[None, :]).sum(0)
    scale = floor / math.exp(0.5 * libm.log(unit).mean())
    return np.full(len(taus), scale)


def allan_variance_gauss_markov(sigma, tau_s, T_s):
    """σ_A²(T) of a first-order Gauss-Markov process (see :func:`flicker_components`)."""
    x = T_s / tau_s
    return (2.0 * sigma ** 2 * tau_s / T_s) * (1.0 - (3.0 - 4.0 * libm.exp(-x) + libm.exp(-2 * x)) / (2.0 * x))


# ------------------------------------------------------------------ observation errors
def gimbal_attitude_error(alpha, beta, e_alpha, e_beta, nonorth, outer_axis: int, inner_axis: int):
    """g^b (…, 3): the small angle by which the encoder-derived C_s^b is turned from the
    true one, Ĉ_s^b = (I + g×) C_s^b, to first order.

    With C_s^b = R_o(α) N R_i(β), N = I + ν× the non-orthogonality of the axes, and
    encoder readings α + e_α, β + e_β::

        Ĉ_s^b = R_o(α + e_α) R_i(β + e_β)
              = (I + [e_α u_o + e_β R_o(α) u_i − R_o(α) ν]×) C_s^b

    (R_o(α) commutes with u_o×; R_i(β) u_i = u_i).  The ship attitude from that system,
    Ĉ_b^n = Ĉ_s^n Ĉ_s^bᵀ, then carries φ = −C_b^n g (φ convention C' = (I − φ×) C).

    Parameters
    ----------
    alpha, beta : (…) true outer and inner angles (rad)
    e_alpha, e_beta : (…) encoder errors (rad)
    nonorth : (…, 3) ν (rad), in the outer gimbal's frame
    outer_axis, inner_axis : 0, 1 or 2

    Returns (…, 3) rad, base (body) axes.
    """
    r_o = axis_rotation(outer_axis, alpha)
    u_o = torch.zeros(alpha.shape + (3,), dtype=alpha.dtype)
    u_o[..., outer_axis] = 1.0
    u_i = torch.zeros_like(u_o)
    u_i[..., inner_axis] = 1.0
    inner = matvec(r_o, e_beta.unsqueeze(-1) * u_i - nonorth)
    return e_alpha.unsqueeze(-1) * u_o + inner


def quantise(angle, resolution):
    """The reading of an encoder of step ``resolution`` (rad) at ``angle`` (rad): rounded to
    the nearest step (0: no quantisation)."""
    if resolution <= 0:
        return angle
    return torch.round(angle / resolution) * resolution


def flexure_ar2(sigma: float, period_s: float, damping: float, dt_s: float):
    """A second-order Gauss-Markov flexure sampled every ``dt_s``: the damped oscillator
    β̈ + 2ζω₀β̇ + ω₀²β = w (ω₀ = 2π/period) discretised exactly as the AR(2) process

        β_k = a₁ β_{k−1} + a₂ β_{k−2} + c n_k,   n_k ~ N(0, 1),

    with poles e^{(−ζω₀ ± iω_d) dt} (ω_d = ω₀√(1 − ζ²)): a₁ = 2e^{−ζω₀dt} cos ω_d dt,
    a₂ = −e^{−2ζω₀dt}, and c set so that the stationary variance is σ²:

        Var β = c² (1 − a₂) / ((1 + a₂)((1 − a₂)² − a₁²)).

    Returns (a1, a2, c); its autocorrelation is that of the oscillator at the sample lags,
    ρ(τ) = e^{−ζω₀τ}(cos ω_d τ + ζ/√(1 − ζ²) sin ω_d τ) (tested)."""
    w0 = 2.0 * math.pi / period_s
    r = math.exp(-damping * w0 * dt_s)
    wd = w0 * math.sqrt(1.0 - damping ** 2)
    a1, a2 = 2.0 * r * math.cos(wd * dt_s), -r * r
    gain = (1.0 - a2) / ((1.0 + a2) * ((1.0 - a2) ** 2 - a1 ** 2))
    return a1, a2, sigma / math.sqrt(gain)


def flexure_autocorrelation(lag_s, period_s: float, damping: float):
    """ρ(τ) of the continuous second-order Gauss-Markov flexure (see :func:`flexure_ar2`)."""
    w0 = 2.0 * math.pi / period_s
    wd = w0 * math.sqrt(1.0 - damping ** 2)
    lag = np.abs(np.asarray(lag_s, dtype=np.float64))
    return libm.exp(-damping * w0 * lag) * (np.cos(wd * lag)
                                          + damping / math.sqrt(1 - damping ** 2) * np.sin(wd * lag))


DIURNAL_PERIOD_S = 86400.0

__all__ = ["SOURCES", "FLICKER_TAUS_S", "FLICKER_BAND_S", "FLICKER_STEP_S", "ErrorSources",
           "scale_factor_error", "misalignment_matrix", "flicker_components",
           "allan_variance_gauss_markov", "gimbal_attitude_error", "quantise", "flexure_ar2",
           "flexure_autocorrelation", "DIURNAL_PERIOD_S"]
