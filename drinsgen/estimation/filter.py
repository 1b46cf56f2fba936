"""Batched Kalman / strong tracking filters on the joint 30-state model.

Three variants (``filter.variant``):

* ``kf``: the plain Kalman filter;
* ``stf``: the strong tracking filter with the suboptimal fading factor (Zhou & Frank);
* ``rnstf`` (default): the paper's residual-normalised STF (eqs. 13-18).

One step, for every trajectory of the batch at once (shapes: x (B, 30), P (B, 30, 30))::

    x⁻ = Φ x;   γ = z − H x⁻                                   (innovation)
    V_1 = γγᵀ;  V_k = (ρ V_{k-1} + γγᵀ) / (1 + ρ)             (eq. 14 auxiliaries)
    N = Λ (V − H Q Hᵀ − β R) Λ;   M = Λ H Φ P Φᵀ Hᵀ Λ
    λ = max(1, tr N / tr M)                                    (fading factor, eq. 14)
    P⁻ = λ Φ P Φᵀ + Q                                          (eq. 13)
    S = H P⁻ Hᵀ + R;  K = P⁻ Hᵀ S⁻¹ (Cholesky solve);  x = x⁻ + K γ;  P = P⁻ − K S Kᵀ

with one departure from eq. 13: the bias sums that the observations hardly see
(:func:`unseen_bias_sums`; none with the default 120 s rotation offset, the three gyro sums
and the x accelerometer sum with synchronous rotation) are not faded,

    P⁻ = S Φ P Φᵀ S + Q,   S = √λ I + (1 − √λ) Π_E               (Π_E: their projector)

(a fading that multiplies a prior no observation restores only lets the estimate drift).

Only traces enter λ, so only the diagonals of V, N and M are kept.  Λ is diagonal:
``rnstf`` uses Λ_i² = 1 / E[γ_i²] learnt from a fault-free calibration run (the paper's
eq. 18: each normalised residual component then has unit mean square); ``stf`` uses the
SI units as they are (Λ = I in SI), so the largest-valued components dominate the trace,
which is what the normalisation fixes.

Two forms of P (``filter.form``, :func:`resolve_form`): ``covariance`` carries P itself,
``square_root`` its upper-triangular factor U (P = U Uᵀ), propagated and updated by
orthogonal triangularisations (:meth:`StrongTrackingFilter.reference_sqrt_step`), so that P
is positive semi-definite by construction and S ≥ R in any precision; ``auto`` takes the
square-root form in float32 and the covariance form, up to twice as fast, in float64.  Two
implementations of each step, one choice per run (``backend``, :mod:`drinsgen.backend`):
:meth:`StrongTrackingFilter.reference_step` and :meth:`StrongTrackingFilter.
reference_sqrt_step`, the equations in eager PyTorch (the specification, the test oracle and
the GPU path), and the compiled CPU kernels of :mod:`drinsgen.kernels.filter`, tested against
them.

Numerics.  The observation sees only *differences* of the two systems' navigation errors,
so the common mode (φ_1 + φ_2, δv_1 + δv_2, …) is unobservable.  In the x_1, x_2
coordinates the small observed differences are then differences of large, strongly
correlated numbers, and every fading step λ > 1 multiplies the unobservable covariance
again.  The filter therefore runs in an exactly equivalent, orthonormal basis
``y = T x = [(x1_nav - x2_nav)/√2, (x1_nav + x2_nav)/√2, ε1, ∇1, ε2, ∇2]``, scaled by
D (arcsec, mm/s, 1e-7 rad, 0.1 m, 0.001 °/h, µg) so that every state is O(1).  A ceiling
(:data:`STATE_CEILING`, far above any real error or fault) bounds every variance by a
congruence scaling (in the square-root form, a scaling of U's rows) that keeps P symmetric
positive definite; without fading it never binds for the observable states.  Even so P
spans 13 decades (common modes at their ceiling, observed differences far below): float64
holds that, float32 does not, and the covariance form in float32 loses positive
definiteness after strong fading before convergence (``tests/estimation/
test_filter_stress.py``).  There, and only there, a state whose variance rounding has
driven to ≤ 0 is restarted uncorrelated at its ceiling (a *variance reset*: counted in
``variance_resets`` and in every shard); the square-root form has no such path and needs
none, and in float64 the covariance form never takes it (the stress suite checks both).
In the covariance form P is symmetrised after each update; S is factored with a Cholesky
decomposition and no matrix is ever inverted explicitly.  The filter is open loop: it
estimates, and feeds nothing back into the two systems.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import torch

from ..backend import kernel_threads, resolve_backend
from ..model import earth
from ..model.batched import matmul, matvec, rowdot
from ..model.imu import ImuGrade, random_walk_variance_si
from ..model.limits import require_positive
from ..model.nominal import NominalModel
from ..model.observation import MINUS, N_OBS, PLUS, selection_matrix
from ..model.sensors import STATE_INDEX
from ..model.units import ARCSEC, DPH, UG

VARIANTS = ("kf", "stf", "rnstf")
#: how P is carried: ``covariance`` (P itself), ``square_root`` (its upper-triangular factor
#: U, P = U Uᵀ), ``auto`` (square_root in float32, covariance in float64)
FORMS = ("auto", "covariance", "square_root")
N_NAV2 = 18  # navigation states of both systems (the y basis puts them first)

_SYSTEM_SCALE = [ARCSEC] * 3 + [1e-3] * 3 + [1e-7, 1e-7, 0.1] + [1e-3 * DPH] * 3 + [UG] * 3
#: (30,) scale of each joint state in SI: x_SI = D x_scaled
STATE_SCALE = np.array(_SYSTEM_SCALE * 2)
#: (9,) scale of each observation component (the scale of the states it selects)
OBS_SCALE = STATE_SCALE[list(PLUS)]
assert np.allclose(STATE_SCALE[[m for m in MINUS if m >= 0]], OBS_SCALE[:7])

#: 1-σ ceiling of every state in the y basis (scaled units): navigation differences and
#: common modes 1 deg, 10 m/s, ~64 km, 1 km; biases 10 °/h and 10⁴ µg.  Free-inertial errors
#: and faults of any grade we model stay far below these over 72 h; the ceiling only stops
#: repeated fading factors λ > 1 from inflating the weakly observed and unobservable parts of
#: P without bound (which overflows float32 within minutes when Λ is badly chosen).
NAV_CEILING = [3600.0] * 3 + [1e4] * 3 + [1e5, 1e5, 1e4]
STATE_CEILING = np.array(NAV_CEILING * 2 + [1e4] * 12)


#: y-basis states the observation reaches: the nine differences, the common vertical channel
#: (δv_U, δh: the depth gauges observe each height) and the twelve biases.  The remaining
#: common-mode states (attitude, horizontal velocity and position) are unobservable.
OBSERVABLE_STATES = tuple(range(9)) + (14, 17) + tuple(range(18, 30))


#: a bias sum ε₁+ε₂ or ∇₁+∇₂ (one axis) counts as unseen when the observations of the first
#: :data:`UNSEEN_HORIZON_S` give it less information than its prior had (its variance not
#: even halved), so that its estimate is still the prior's
UNSEEN_INFORMATION = 1.0
UNSEEN_HORIZON_S = 7200.0


def sum_difference_basis() -> torch.Tensor:
    """Orthonormal T (30, 30): y = T x, y = [d_nav (9), s_nav (9), biases1 (6), biases2 (6)].

    d_nav = (x1_nav − x2_nav)/√2 and s_nav = (x1_nav + x2_nav)/√2, x in the joint 30-state
    order of :mod:`drinsgen.model.error_model`.

    Returns
    -------
    (30, 30) float64: T, with T Tᵀ = I.
    """
    t = torch.zeros(30, 30, dtype=torch.float64)
    r = 1.0 / math.sqrt(2.0)
    for i in range(9):
        t[i, i], t[i, 15 + i] = r, -r
        t[9 + i, i], t[9 + i, 15 + i] = r, r
    for i in range(6):
        t[18 + i, 9 + i] = 1.0
        t[24 + i, 24 + i] = 1.0
    return t


def unseen_bias_sums(nominal: NominalModel, settings: FilterSettings, backend: str = "auto") -> tuple:
    """The bias sums that the observations hardly see, which the fading must leave alone.

    The observation sees differences of the two systems; a sum of their biases reaches it
    only through the rotation schemes' difference (the 120 s offset makes the sums well
    observable) or weak couplings (the Coriolis and gravity-gradient paths into the depth
    gauges).  With synchronous rotation the gyro sums get a few 10⁻⁴ of their prior
    information in two hours and the x accelerometer sum 0.11 of it; a fading factor
    λ > 1 then multiplies a prior that no observation restores, and the estimate drifts
    with whatever the observations' common part does (docs/synchronous_rotation.md).  Measured as the paper's observability degree
    (eq. 10) of each sum direction e = (b₁ₖ + b₂ₖ)/√2: η = eᵀ P₀ e / eᵀ P_T e after the
    Kalman filter's covariance recursion (λ ≡ 1, biases constant) over the first
    :data:`UNSEEN_HORIZON_S` of the run; unseen where η − 1 < :data:`UNSEEN_INFORMATION`.

    Parameters
    ----------
    nominal : the run's nominal model;  settings : the filter's (P₀)
    backend : :mod:`drinsgen.backend` of the recursion (the run's: the two agree to 10⁻¹²,
        so the answer is the same; it is found once per nominal model and P₀ in a process)

    Returns
    -------
    tuple of k in 0…5 (ε_x, ε_y, ε_z, ∇_x, ∇_y, ∇_z): the unseen sums, () when there are none.
    """
    key = (nominal.s, settings.level_arcsec, settings.heading_arcsec, settings.velocity_mps,
           settings.position_m, settings.height_m, settings.gyro_dph, settings.acc_ug)
    try:
        hash(key)
    except TypeError:  # a scenario built by hand with a list in it: not cached
        key = object()
    if key not in _UNSEEN:
        sc = replace(nominal.s, duration_s=min(UNSEEN_HORIZON_S, nominal.s.duration_s))
        horizon = NominalModel(sc, nominal.device)
        kf = StrongTrackingFilter(replace(settings, variant="kf", bias_walk_scale=0.0,
                                          form="covariance"), horizon, 1, torch.float64,
                                  horizon.device, backend=backend)
        p0 = kf.P[0].clone()
        for chunk in horizon.chunks():
            kf.run(chunk.phi, torch.zeros(1, chunk.t_s.shape[0], N_OBS, dtype=torch.float64,
                                          device=horizon.device))
        pt = kf.P[0]
        unseen = []
        for k in range(6):
            a, b = N_NAV2 + k, N_NAV2 + 6 + k  # the y basis: b₁ then b₂
            prior = p0[a, a] + p0[b, b] + 2 * p0[a, b]
            after = pt[a, a] + pt[b, b] + 2 * pt[a, b]
            if float(prior / after) - 1.0 < UNSEEN_INFORMATION:
                unseen.append(k)
        _UNSEEN[key] = tuple(unseen)
    return _UNSEEN[key]


_UNSEEN: dict = {}  # unseen_bias_sums for each nominal model and P₀ (a run makes several filters)


def resolve_form(form: str, dtype) -> str:
    """``covariance`` or ``square_root`` for ``form`` (one of :data:`FORMS`) in ``dtype``:
    ``auto`` takes the square-root form in float32, whose 7 digits cannot hold the
    covariance's range (the common modes near their ceiling, the observed differences far
    below), and the covariance form in float64, where that range fits and which is faster."""
    if form not in FORMS:
        raise ValueError(f"filter.form: {form!r}; allowed: {', '.join(FORMS)}")
    if form == "auto":
        return "square_root" if dtype == torch.float32 else "covariance"
    return form


def upper_triangular_factor(a: torch.Tensor) -> torch.Tensor:
    """The upper-triangular U with a non-negative diagonal and U Uᵀ = A Aᵀ.

    An orthogonal triangularisation of the pre-array A from the right (A Θ = [U 0]), done as
    the QR decomposition of (J A)ᵀ with J the exchange matrix: (J A)ᵀ = Q R gives
    A Aᵀ = J Rᵀ R J, so U = J Rᵀ J.  U is unique (the Cholesky factor of A Aᵀ in reversed
    order), so any orthogonal triangularisation, the compiled kernel's Householder sweep
    included, gives the same U to rounding.

    Parameters
    ----------
    a : (B, n, k) with k ≥ n

    Returns
    -------
    (B, n, n): U, upper triangular, diagonal ≥ 0.
    """
    r = torch.linalg.qr(a.flip(-2).transpose(-1, -2), mode="r").R
    u = r.transpose(-1, -2).flip(-2, -1)
    sign = torch.where(torch.diagonal(u, dim1=-2, dim2=-1) < 0, -1.0, 1.0).to(u.dtype)
    return u * sign.unsqueeze(-2)


def upper_cholesky(p: torch.Tensor) -> torch.Tensor:
    """U upper triangular with U Uᵀ = P (P (…, n, n) symmetric positive definite)."""
    return torch.linalg.cholesky(p.flip(-2, -1)).flip(-2, -1)


class _TiledState:
    """An attribute of the filter's state (x, P or V) that the compiled kernel may be holding
    in lane tiles: reading or setting it converts the tiles back first."""

    def __set_name__(self, owner, name):
        self.name = "_" + name

    def __get__(self, filt, owner=None):
        if filt is None:
            return self
        filt._untile()
        return getattr(filt, self.name)

    def __set__(self, filt, value):
        filt._untile()
        setattr(filt, self.name, value)


@dataclass(frozen=True)
class FilterSettings:
    variant: str = "rnstf"
    form: str = "auto"  # FORMS
    forgetting: float = 0.95  # ρ
    weakening: float = 3.0  # β
    bias_walk_scale: float = 1.0  # multiplies the bias random-walk density of the IMU grade
    # initial 1-σ of the filter (P0)
    level_arcsec: float = 5.0
    heading_arcsec: float = 60.0
    velocity_mps: float = 0.001
    position_m: float = 1.0
    height_m: float = 0.1
    gyro_dph: float = 0.005
    acc_ug: float = 20.0
    # residual normalisation: "auto" (calibration run) or 9 explicit weights Λ_i²
    normalisation: object = "auto"
    calibration_trajectories: int = 8
    calibration_h: float = 3.0
    calibration_skip_h: float = 1.0

    def validate(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"filter.variant: {self.variant!r}; allowed: {', '.join(VARIANTS)}")
        if self.form not in FORMS:
            raise ValueError(f"filter.form: {self.form!r}; allowed: {', '.join(FORMS)}")
        if not 0.0 < self.forgetting < 1.0:
            raise ValueError(f"filter.forgetting: {self.forgetting}; allowed: 0 < ρ < 1 "
                             "(the paper: 0.95-0.995)")
        if self.weakening < 1.0:
            raise ValueError(f"filter.weakening: {self.weakening}; allowed: β >= 1")
        for f in ("level_arcsec", "heading_arcsec", "velocity_mps", "position_m", "height_m",
                  "gyro_dph", "acc_ug", "bias_walk_scale"):
            require_positive(f"filter.{f}", getattr(self, f))
        if self.normalisation != "auto":
            w = list(self.normalisation)
            if len(w) != N_OBS or min(w) <= 0:
                raise ValueError("filter.normalisation: 'auto' or 9 positive weights, "
                                 f"got {self.normalisation!r}")
        if self.calibration_skip_h >= self.calibration_h:
            raise ValueError("filter.calibration_skip_h must be < filter.calibration_h")


def initial_covariance_diag(settings: FilterSettings, latitude_rad: float) -> np.ndarray:
    """P0 diagonal in SI.

    Parameters
    ----------
    settings : FilterSettings
        The filter's initial 1-σ (arcsec, m/s, m, deg/h, µg).
    latitude_rad : float
        Latitude (rad) at which the position σ (m) is turned into δL, δλ.

    Returns
    -------
    (30,) float64: the initial variances, joint-state order, SI squared.
    """
    r_m, r_n = earth.radii(torch.tensor(latitude_rad, dtype=torch.float64))
    lev, hdg = settings.level_arcsec * ARCSEC, settings.heading_arcsec * ARCSEC
    v, p = settings.velocity_mps, settings.position_m
    one = [lev, lev, hdg, v, v, v, p / float(r_m), p / (float(r_n) * math.cos(latitude_rad)),
           settings.height_m] + [settings.gyro_dph * DPH] * 3 + [settings.acc_ug * UG] * 3
    return np.array(one * 2) ** 2


def process_noise_diag(settings: FilterSettings, grade: ImuGrade, dt_s: float) -> np.ndarray:
    """(30,) per-step Q diagonal in SI: ARW/VRW on φ/δv, random walk on the biases.

    The filter's model comes from the IMU specification, not from the truth switch
    ``imu.noise``, so a noise-free truth is still filtered with a realistic Q.

    Parameters
    ----------
    settings : FilterSettings
        Its ``bias_walk_scale`` multiplies the bias random walk.
    grade : ImuGrade
        The IMU specification (ARW, VRW, instability σ and τ).
    dt_s : float
        Filter step (s).

    Returns
    -------
    (30,) float64: per-step variances, joint-state order: N² dt on φ (rad²) and δv
    ((m/s)²), 0 on δp, 2σ²/τ · dt on ε ((rad/s)²) and ∇ ((m/s²)²).
    """
    spec = replace(grade, noise=True)
    white = spec.white_density_si  # gyro1, gyro2, acc1, acc2
    walk = random_walk_variance_si(spec) * settings.bias_walk_scale
    q = []
    for k in (0, 1):
        g, a = slice(3 * k, 3 * k + 3), slice(6 + 3 * k, 9 + 3 * k)
        q += list(white[g] ** 2 * dt_s) + list(white[a] ** 2 * dt_s) + [0.0, 0.0, 0.0]
        q += list(walk[g] * dt_s) + list(walk[a] * dt_s)
    return np.array(q)


@dataclass
class FilterOutput:
    """Per-step outputs of one chunk (SI)."""

    theta: torch.Tensor  # (B, n, 12) estimated biases in the sensor order, SI
    residual: torch.Tensor  # (B, n, 9) innovation γ_k, SI
    fading: torch.Tensor  # (B, n) λ_k
    theta_var: torch.Tensor | None = None  # (B, n, 12) variance of θ̂ in SI, if asked
    innovation_var: torch.Tensor | None = None  # (B, n, 9) diagonal of S_k, SI²
    nis: torch.Tensor | None = None  # (B, n) normalised innovation squared γ_kᵀ S_k⁻¹ γ_k


class StrongTrackingFilter:
    """Batched KF/STF/RN-STF.  State lives in scaled coordinates in ``dtype``."""

    def __init__(self, settings: FilterSettings, nominal: NominalModel, batch: int,
                 dtype=torch.float64, device="cpu", weights=None, backend: str = "auto",
                 rows=None):
        """The filter of ``batch`` trajectories on ``nominal``'s model (the navigation
        computer's: the IMU grade's noise for Q, the observation's σ for R, the time step
        and latitude), in ``dtype`` on ``device``.  ``weights``: Λ² (9,) for the rnstf
        variant; ``backend``: :mod:`drinsgen.backend`; ``rows``: the observation
        components used (default all nine)."""
        self.settings = settings
        sc = nominal.s
        grade, dt_s, latitude_rad = sc.imu, sc.dt_s, math.radians(sc.motion.latitude_deg)
        obs_sigma_si = nominal.obs_sigma_si
        self.backend = resolve_backend(backend, device)
        self.dtype, self.device = dtype, torch.device(device)
        opts = dict(dtype=dtype, device=self.device)
        self.d = torch.as_tensor(STATE_SCALE, dtype=torch.float64, device=self.device)
        # rows: which of the 9 observation components the filter uses (default all; the
        # observability analysis uses the velocity-position subset "VP")
        self._all_rows = rows is None or list(rows) == list(range(N_OBS))
        self.obs_rows = torch.arange(N_OBS, device=self.device) if rows is None else \
            torch.as_tensor(list(rows), device=self.device)
        self.dz = torch.as_tensor(OBS_SCALE, dtype=torch.float64, device=self.device)[self.obs_rows]
        self.t = sum_difference_basis().to(self.device)
        self.h = matmul(selection_matrix(dtype=torch.float64, device=self.device)[self.obs_rows],
                        self.t.T).to(dtype)
        self.ht = self.h.T.contiguous()
        self.r = ((obs_sigma_si.to(self.device)[self.obs_rows] / self.dz) ** 2).to(dtype)
        q = torch.as_tensor(process_noise_diag(settings, grade, dt_s), dtype=torch.float64,
                            device=self.device) / self.d ** 2
        # both systems share the same Q and P0, so T keeps them diagonal
        self.q_mat = matmul(matmul(self.t, torch.diag(q)), self.t.T).to(dtype)
        self.hqh = torch.diagonal(matmul(matmul(self.h, self.q_mat), self.ht))
        p0 = torch.as_tensor(initial_covariance_diag(settings, latitude_rad),
                             dtype=torch.float64, device=self.device) / self.d ** 2
        self._tiles = None  # the compiled kernel's (x, P, V) in lane tiles, between chunks
        self._model = None  # the compiled kernel's constants (made on its first call)
        self.form = resolve_form(settings.form, dtype)
        # the bias sums the fading leaves alone (none with the default rotation offset);
        # the plain Kalman filter never fades
        self.unseen = () if settings.variant == "kf" else unseen_bias_sums(nominal, settings, self.backend)
        pi = torch.zeros(30, 30, dtype=torch.float64)
        for k in self.unseen:
            e = torch.zeros(30, dtype=torch.float64)
            e[N_NAV2 + k] = e[N_NAV2 + 6 + k] = 1.0 / math.sqrt(2.0)
            pi += torch.outer(e, e)
        #: (30, 30) Π_E, the projector on the unseen bias sums (y basis)
        self.unseen_projector = pi.to(**opts)
        self.x = torch.zeros(batch, 30, **opts)
        p0_y = matmul(matmul(self.t, torch.diag(p0)), self.t.T)
        if self.form == "square_root":
            p0_y = upper_cholesky(p0_y)
        self.C = p0_y.to(dtype).expand(batch, 30, 30).clone()
        self.ceiling = (torch.as_tensor(STATE_CEILING, dtype=torch.float64) ** 2).to(**opts)
        self.q_diag = torch.diagonal(self.q_mat).contiguous()
        off = self.q_mat - torch.diag(self.q_diag)
        assert float(off.abs().max()) <= 1e-12 * float(self.q_diag.abs().max()), \
            "Q must stay diagonal in the y basis"
        self.q_mat = torch.diag(self.q_diag)
        # Q^½ as the columns of the states Q drives (the square-root form's pre-array)
        driven = torch.nonzero(self.q_diag > 0).flatten()
        self.q_sqrt = torch.diag(self.q_diag.sqrt())[:, driven].contiguous()
        # sparse form of H for the kernel: row r = va[r]·y[ia[r]] + vb[r]·y[ib[r]]
        ia, ib, va, vb = [], [], [], []
        for row in self.h.double().cpu():
            nz = torch.nonzero(row).flatten().tolist()
            if not 1 <= len(nz) <= 2:
                raise AssertionError("each observation row must select one or two states")
            ia.append(nz[0])
            va.append(float(row[nz[0]]))
            ib.append(nz[-1])
            vb.append(float(row[nz[1]]) if len(nz) == 2 else 0.0)
        self.h_ia = torch.tensor(ia, device=self.device)
        self.h_ib = torch.tensor(ib, device=self.device)
        self.h_va = torch.tensor(va, **opts)
        self.h_vb = torch.tensor(vb, **opts)
        self.n_steps = 0
        #: (B,) steps at which a variance had to be reset (see :mod:`drinsgen.kernels.filter`)
        self.variance_resets = torch.zeros(batch, dtype=torch.long)
        self.V = None
        if settings.variant == "stf":
            self.w = (self.dz ** 2).to(dtype)  # the trace in SI units
        elif settings.variant == "rnstf":
            if weights is None:
                raise ValueError("filter.normalisation: the rnstf variant needs Λ "
                                 "(run the calibration or give 9 weights)")
            self.w = torch.as_tensor(weights, **opts)[self.obs_rows]
        else:
            self.w = None
        # θ in the y basis: ε1, ε2, ∇1, ∇2 in the paper's sensor order
        self.theta_index = torch.tensor([18, 19, 20, 24, 25, 26, 21, 22, 23, 27, 28, 29],
                                        device=self.device)
        self.theta_scale = self.d[torch.tensor(STATE_INDEX, device=self.device)]

    # The state: x (B, 30), C (B, 30, 30) (P itself, or its upper-triangular factor U in the
    # square-root form) and the fading auxiliaries V (B, m) (None before the first step).  The
    # compiled kernel keeps them in its lane tiles from chunk to chunk; reading or setting
    # them here converts them back first.
    x = _TiledState()
    C = _TiledState()
    V = _TiledState()

    @property
    def P(self) -> torch.Tensor:
        """(B, 30, 30) the covariance in the scaled y basis: the filter's own in the
        covariance form; U Uᵀ formed in float64 in the square-root form (the product in
        float32 would round the smallest variances away, 13 decades below the largest)."""
        c = self.C
        if self.form == "covariance":
            return c
        c = c.double()
        p = c @ c.transpose(-1, -2)
        return 0.5 * (p + p.transpose(-1, -2))

    @property
    def U(self) -> torch.Tensor:
        """(B, 30, 30) the upper-triangular factor of P (square-root form only)."""
        if self.form != "square_root":
            raise AttributeError("U: the filter carries P itself (filter.form=covariance)")
        return self.C

    def _untile(self):
        if self._tiles is not None:
            from ..kernels.filter import from_tiles
            B = self.variance_resets.shape[0]
            self._x, self._C, self._V = (torch.from_numpy(from_tiles(a, B).copy()) for a in self._tiles)
            self._tiles = None

    def scaled_transition(self, phi_si: torch.Tensor, dtype=None) -> torch.Tensor:
        """Φ_y = T D⁻¹ Φ D Tᵀ, (n, 30, 30) in ``dtype`` (default: the filter's)."""
        phi_s = phi_si.to(self.device) * self.d.unsqueeze(0) / self.d.unsqueeze(1)
        return (self.t @ phi_s @ self.t.T).to(dtype or self.dtype)

    def covariance_si(self) -> torch.Tensor:
        """(B, 30, 30) float64 P in SI, in the original joint-state order."""
        p = self.t.T @ self.P.double() @ self.t
        return p * self.d.unsqueeze(-1) * self.d.unsqueeze(-2)

    # ------------------------------------------------------------------ steps
    def _fading(self, V, gamma, m_diag):
        """Suboptimal fading factor λ (B,) and the updated V diagonal (eq. 14)."""
        s = self.settings
        g2 = gamma * gamma
        V = g2 if V is None else (s.forgetting * V + g2) / (1.0 + s.forgetting)
        tr_n = rowdot(V - self.hqh - s.weakening * self.r, self.w)
        tr_m = rowdot(m_diag, self.w)
        return torch.clamp(tr_n / tr_m, min=1.0), V

    def reference_step(self, f, x, P, V, z):
        """One step of the filter for the whole batch, written as the equations read: the
        specification the compiled kernel is tested against, and the device path.

        Parameters
        ----------
        f : (30, 30) Φ_y, the transition in the scaled y basis (:meth:`scaled_transition`)
        x : (B, 30) state estimate; P : (B, 30, 30) its covariance
        V : (B, m) diagonal of the fading auxiliary matrix, None before the first step
        z : (B, m) scaled observation

        Returns x, P, V after the update, the innovation γ (B, m), the fading factor λ
        (B,) (None for the plain Kalman filter), the diagonal of S (B, m) and the normalised
        innovation squared γᵀ S⁻¹ γ (B,).
        """
        # x⁻ = Φ x
        x = matvec(f, x)
        # Φ P Φᵀ
        P0 = f @ P @ f.T
        # γ = z − H x⁻
        gamma = z - matvec(self.h, x)
        lam = None
        if self.settings.variant != "kf":
            # M = H Φ P Φᵀ Hᵀ (its diagonal: only traces enter λ)
            m_diag = torch.diagonal(self.h @ P0 @ self.ht, dim1=-2, dim2=-1)
            # V_k = (ρ V_{k-1} + γγᵀ) / (1 + ρ),  λ = max(1, tr N / tr M)   (eq. 14)
            lam, V = self._fading(V, gamma, m_diag)
            if self.unseen:
                # S Φ P Φᵀ S, S = √λ I + (1 − √λ) Π_E: no fading along the unseen sums
                S = self._fading_matrix(lam)
                P0 = S @ P0 @ S
            else:
                # λ Φ P Φᵀ                                                   (eq. 13)
                P0 = lam.view(-1, 1, 1) * P0
        # P⁻ = λ Φ P Φᵀ + Q
        P_pred = P0 + self.q_mat
        # P⁻ Hᵀ
        pht = P_pred @ self.ht
        # S = H P⁻ Hᵀ + R
        S = self.h @ pht + torch.diag(self.r)
        # S = L Lᵀ
        L, info = torch.linalg.cholesky_ex(S)
        if bool(info.any()):
            raise FloatingPointError("innovation covariance S lost positive definiteness")
        # ν = L⁻¹ γ, so that γᵀ S⁻¹ γ = νᵀ ν (the χ² statistic of the innovation)
        nu = torch.linalg.solve_triangular(L, gamma.unsqueeze(-1), upper=False).squeeze(-1)
        # K = P⁻ Hᵀ S⁻¹, by two triangular solves with L (no inverse is formed)
        K = torch.cholesky_solve(pht.transpose(-1, -2), L).transpose(-1, -2)
        # x = x⁻ + K γ
        x = x + (K @ gamma.unsqueeze(-1)).squeeze(-1)
        # P = P⁻ − K H P⁻
        P = P_pred - K @ pht.transpose(-1, -2)
        return x, P, V, gamma, lam, torch.diagonal(S, dim1=-2, dim2=-1), (nu * nu).sum(-1)

    def _fading_matrix(self, lam):
        """(B, 30, 30) S = √λ I + (1 − √λ) Π_E: the fading's square root, λ on every
        direction but the unseen bias sums (:func:`unseen_bias_sums`), which keep 1."""
        sl = lam.sqrt().view(-1, 1, 1)
        eye = torch.eye(30, dtype=lam.dtype, device=lam.device)
        return sl * eye + (1.0 - sl) * self.unseen_projector

    def reference_sqrt_step(self, f, x, U, V, z):
        """One step of the square-root form for the whole batch: the same filter as
        :meth:`reference_step`, with P carried as its upper-triangular factor U (P = U Uᵀ),
        so that P stays symmetric positive semi-definite by construction and S = H P⁻ Hᵀ + R
        ≥ R in any precision.  Both products are orthogonal triangularisations of a
        pre-array (the array algorithms of Kailath, Sayed and Hassibi, *Linear Estimation*,
        § 12.3), so every number stays within the range of U, half the decades of P.

        Parameters
        ----------
        f : (30, 30) Φ_y;  x : (B, 30);  U : (B, 30, 30) upper triangular
        V : (B, m) or None;  z : (B, m), as in :meth:`reference_step`

        Returns x, U, V, γ, λ, diag S and γᵀ S⁻¹ γ, as :meth:`reference_step` returns.
        """
        B, m = x.shape[0], z.shape[-1]
        # x⁻ = Φ x
        x = matvec(f, x)
        # Φ U, a factor of Φ P Φᵀ
        FU = f @ U
        # γ = z − H x⁻
        gamma = z - matvec(self.h, x)
        lam = None
        if self.settings.variant != "kf":
            # M = H Φ P Φᵀ Hᵀ: its diagonal is the squared row norms of H Φ U
            HFU = self.h @ FU
            m_diag = (HFU * HFU).sum(-1)
            # V_k = (ρ V_{k-1} + γγᵀ) / (1 + ρ),  λ = max(1, tr N / tr M)   (eq. 14)
            lam, V = self._fading(V, gamma, m_diag)
            if self.unseen:
                # S Φ U, a factor of S Φ P Φᵀ S (no fading along the unseen sums)
                FU = self._fading_matrix(lam) @ FU
            else:
                # √λ Φ U, a factor of λ Φ P Φᵀ                                (eq. 13)
                FU = lam.sqrt().view(-1, 1, 1) * FU
        # U⁻ U⁻ᵀ = P⁻ = λ Φ P Φᵀ + Q:  [√λ Φ U, Q^½] Θ = [U⁻, 0]
        U_pred = upper_triangular_factor(torch.cat([FU, self.q_sqrt.expand(B, -1, -1)], -1))
        # [[U⁻, 0], [H U⁻, R^½]] Θ = [[U, K̄], [0, S^½]]:  S = S^½ S^½ᵀ, K̄ = P⁻ Hᵀ S^-½ᵀ,
        # U Uᵀ = P⁻ − K̄ K̄ᵀ = P⁻ − P⁻ Hᵀ S⁻¹ H P⁻
        pre = torch.zeros(B, 30 + m, 30 + m, dtype=x.dtype, device=x.device)
        pre[:, :30, :30] = U_pred
        pre[:, 30:, :30] = self.h @ U_pred
        pre[:, 30:, 30:] = torch.diag(self.r.sqrt())
        post = upper_triangular_factor(pre)
        U, k_bar, s_half = post[:, :30, :30], post[:, :30, 30:], post[:, 30:, 30:]
        # ν = S^-½ γ, so that γᵀ S⁻¹ γ = νᵀ ν
        nu = torch.linalg.solve_triangular(s_half, gamma.unsqueeze(-1), upper=True).squeeze(-1)
        # x = x⁻ + K γ = x⁻ + K̄ ν
        x = x + (k_bar @ nu.unsqueeze(-1)).squeeze(-1)
        return x, U.contiguous(), V, gamma, lam, (s_half * s_half).sum(-1), (nu * nu).sum(-1)

    def run(self, phi_si: torch.Tensor, z_si: torch.Tensor, keep_theta_var: bool = False) -> FilterOutput:
        """Filter one chunk of n steps for the whole batch (eqs. 13-18).

        Parameters
        ----------
        phi_si : (n, 30, 30) float64, Φ_k in SI, shared by the batch (the nominal model's)
        z_si : (B, n, 9) the observations in SI (the rows the filter uses are picked here)
        keep_theta_var : also return the variances of θ̂

        Returns a :class:`FilterOutput`: θ̂ (B, n, 12) in SI (rad/s, m/s²; sensor order),
        the innovations γ (B, n, m) in SI, the fading factors λ (B, n) and, if asked, θ̂'s
        variances (B, n, 12), all float64; the state (x, P, V) carries over to the next
        chunk."""
        z = z_si.to(self.device)
        if not self._all_rows:  # a subset of the rows (a copy; all of them need none)
            z = z[..., self.obs_rows]
        z = (z / self.dz).to(self.dtype)
        if self.backend == "compiled":
            return self._run_compiled(phi_si, z, keep_theta_var)
        phi = self.scaled_transition(phi_si)
        B, n = z.shape[0], z.shape[1]
        opts = dict(dtype=self.dtype, device=self.device)
        xs = torch.empty(B, n, 30, **opts)
        gammas = torch.empty(B, n, len(self.obs_rows), **opts)
        fading = torch.ones(B, n, **opts)
        svar = torch.empty(B, n, len(self.obs_rows), **opts)
        nis = torch.empty(B, n, **opts)
        pd = torch.empty(B, n, 12, **opts) if keep_theta_var else None
        x, C, V = self.x, self.C, self.V
        for j in range(n):
            if self.form == "square_root":
                x, C, V, gamma, lam, svar[:, j], nis[:, j] = self.reference_sqrt_step(
                    phi[j], x, C, V, z[:, j])
                # the variance ceiling, P ← diag(c) P diag(c), is a scaling of U's rows
                diag = (C * C).sum(-1)
                if bool((diag > self.ceiling).any()):
                    C = C * torch.sqrt(torch.clamp(self.ceiling / diag, max=1.0)).unsqueeze(-1)
                    diag = (C * C).sum(-1)
            else:
                x, C, V, gamma, lam, svar[:, j], nis[:, j] = self.reference_step(
                    phi[j], x, C, V, z[:, j])
                C, diag = self._bounded(C)
            self.n_steps += 1
            xs[:, j] = x
            gammas[:, j] = gamma
            if lam is not None:
                fading[:, j] = lam
            if keep_theta_var:
                pd[:, j] = diag[:, self.theta_index]
        self.x, self.C, self.V = x, C, V
        return self._output(xs[..., self.theta_index], gammas, fading, pd, svar, nis)

    def _bounded(self, P):
        """The covariance form's repairs after an update: the variance ceiling, a variance
        reset where rounding has lost a variance, and symmetrisation.  Returns P and its
        diagonal."""
        diag = torch.diagonal(P, dim1=-2, dim2=-1)
        if bool((diag > self.ceiling).any()):
            c = torch.sqrt(torch.clamp(self.ceiling / diag, max=1.0))
            P = P * c.unsqueeze(-1) * c.unsqueeze(-2)
        lost = ~(torch.diagonal(P, dim1=-2, dim2=-1) > 0)  # see filter_kernel: variance reset
        if bool(lost.any()):
            self.variance_resets += lost.any(-1).cpu().long()
            P = torch.where(lost.unsqueeze(-1) | lost.unsqueeze(-2), torch.zeros_like(P), P)
            P = P + torch.diag_embed(torch.where(lost, self.ceiling, torch.zeros_like(self.ceiling)))
        # without this, float32 loses positive definiteness within seconds of the start
        P = 0.5 * (P + P.transpose(-1, -2))
        return P, torch.diagonal(P, dim1=-2, dim2=-1)

    def _output(self, theta, gammas, fading, pvar, svar, nis) -> FilterOutput:
        """The outputs in float64 SI, in new tensors (the compiled kernel writes them so)."""
        theta = theta.double() * self.theta_scale
        residual = gammas.double() * self.dz
        theta_var = pvar.double() * self.theta_scale ** 2 if pvar is not None else None
        return FilterOutput(theta, residual, fading.to(torch.float64, copy=True), theta_var,
                            svar.double() * self.dz ** 2, nis.double())

    def _navigation_blocks(self, phi_si: torch.Tensor):
        """The blocks of Φ_y that the compiled kernel uses, formed from Φ's blocks directly
        (see :mod:`drinsgen.kernels.filter`).  With Φ = blkdiag(Φ₁, Φ₂), Φ_i = [[A, B_i], [0, I]]
        and A common to both systems (they follow the same nominal motion),

            Φ_y = | A   0   G₁  −G₂ |    in the scaled y basis: A ← D⁻¹ A D,
                  | 0   A   G₁   G₂ |    G_i = D⁻¹ B_i D / √2
                  | 0   0   I       |

        exactly: A₊ = A and A₋ = 0, where T Φ Tᵀ would leave rounding in both.

        Returns A (n, 9, 9) and G (n, 9, 30) (G₁ in columns 18-23, G₂ in 24-29: indexed by
        the y state it multiplies, as P's rows are) in the filter's dtype, and the nonzero
        columns of the rows of A, G₁ and G₂ (unions over the chunk) as unsigned pointers
        (3, 10) into unsigned column lists (4, 81): A's columns for P_d (list 0) and P_s
        (list 1, the same + 9), G₁'s (2), G₂'s (3).  Unsigned, because Numba wraps around a
        signed index it cannot prove non-negative, a fix-up per access that made the inner
        loops as many integer instructions as arithmetic.  Raises if Φ lacks the structure
        (the joint model always has it; a Φ from elsewhere may not)."""
        phi = phi_si.to(torch.float64).cpu().numpy()
        n = phi.shape[0]
        a, b1, b2 = phi[:, :9, :9], phi[:, :9, 9:15], phi[:, 15:24, 24:30]
        expected = np.zeros_like(phi)
        expected[:, :9, :9] = expected[:, 15:24, 15:24] = a
        expected[:, :9, 9:15], expected[:, 15:24, 24:30] = b1, b2
        expected[:, 9:15, 9:15] = expected[:, 24:, 24:] = np.eye(6)
        if not np.array_equal(phi, expected):
            raise ValueError("the compiled filter needs Φ = blkdiag(Φ₁, Φ₂) with constant biases "
                             "and a navigation block common to both systems; use "
                             "backend='torch'")
        d = self.d.cpu().numpy()
        d_nav, d_bias = d[:9], d[9:15]
        a_s = a * d_nav / d_nav[:, None]
        g = np.zeros((n, 9, 30))
        g[..., N_NAV2:N_NAV2 + 6] = b1 * d_bias / d_nav[:, None] / math.sqrt(2.0)
        g[..., N_NAV2 + 6:] = b2 * d_bias / d_nav[:, None] / math.sqrt(2.0)
        ptr = np.zeros((3, 10), np.uint64)
        col = np.zeros((4, 81), np.uint64)
        for p, block in enumerate((a_s, g[..., N_NAV2:N_NAV2 + 6], g[..., N_NAV2 + 6:])):
            nonzero = (block != 0).any(0)  # (9, columns), union over the chunk
            ptr[p, 1:] = np.cumsum(nonzero.sum(1))
            cols = np.nonzero(nonzero)[1] + (0, N_NAV2, N_NAV2 + 6)[p]
            col[(0, 2, 3)[p], :len(cols)] = cols
        col[1] = col[0] + 9  # the common modes' columns
        np_dtype = np.float64 if self.dtype == torch.float64 else np.float32
        return a_s.astype(np_dtype), g.astype(np_dtype), ptr, col

    def _sqrt_blocks(self, phi_si: torch.Tensor):
        """Φ_y for the square-root kernel: its navigation rows (n, 18, 30), formed from the
        blocks of :meth:`_navigation_blocks` (so both forms filter with the same numbers),
        their nonzero columns (unions over the chunk) and the Householder sweep's lists for
        that pattern (:func:`drinsgen.kernels.filter.householder_lists`, found once per
        pattern).  Returns a :class:`~drinsgen.kernels.filter.SqrtTransition`."""
        from ..kernels import filter as fk
        a, g, _, _ = self._navigation_blocks(phi_si)
        n = a.shape[0]
        f = np.zeros((n, N_NAV2, 30), a.dtype)
        f[:, :9, :9] = f[:, 9:, 9:18] = a
        f[:, :, N_NAV2:N_NAV2 + 6] = np.concatenate([g[..., N_NAV2:N_NAV2 + 6]] * 2, 1)
        f[:, :9, N_NAV2 + 6:] = -g[..., N_NAV2 + 6:]
        f[:, 9:, N_NAV2 + 6:] = g[..., N_NAV2 + 6:]
        nonzero = (f != 0).any(0)
        key = nonzero.tobytes()
        if getattr(self, "_sweep_key", None) != key:
            driven = np.nonzero(self.q_diag.cpu().numpy() > 0)[0]
            self._sweep_key, self._sweep = key, fk.householder_lists(nonzero, driven, self.unseen)
        f_ptr = np.cumsum([0] + list(nonzero.sum(1))).astype(np.uint64)
        f_col = np.nonzero(nonzero)[1].astype(np.uint64)
        f_end = (f_ptr[:-1, None] + np.cumsum(nonzero, 1)).astype(np.uint64)  # (18, 30)
        return fk.SqrtTransition(np.ascontiguousarray(f), f_ptr, f_col, f_end, *self._sweep)

    def _kernel_model(self, np_dtype):
        """The kernel's :class:`~drinsgen.kernels.filter.FilterModel` (made once)."""
        if self._model is None:
            from ..kernels import filter as fk
            vec = lambda t: np.ascontiguousarray(t.cpu().numpy().astype(np_dtype))  # noqa: E731
            s, m = self.settings, len(self.obs_rows)
            self._model = fk.FilterModel(
                h_ia=self.h_ia.numpy().astype(np.uint64), h_ib=self.h_ib.numpy().astype(np.uint64),
                h_va=vec(self.h_va), h_vb=vec(self.h_vb), r=vec(self.r), q=vec(self.q_diag),
                hqh=vec(self.hqh), w=vec(self.w) if self.w is not None else np.ones(m, np_dtype),
                ceiling=vec(self.ceiling), theta_index=self.theta_index.numpy().astype(np.uint64),
                unseen=np.array(self.unseen, np.uint64),
                variant=fk.VARIANT_CODES[s.variant], forgetting=np_dtype(s.forgetting),
                weakening=np_dtype(s.weakening), one=np_dtype(1.0), zero=np_dtype(0.0),
                theta_scale=self.theta_scale.numpy(), gamma_scale=self.dz.numpy(),
                theta_var_scale=(self.theta_scale ** 2).numpy())
        return self._model

    def _run_compiled(self, phi_si, z, keep_theta_var) -> FilterOutput:
        """The chunk in one call of the compiled kernel (state converted to lane tiles)."""
        import numba

        from ..kernels import filter as fk
        if self.form == "square_root":
            tr = self._sqrt_blocks(phi_si)
            np_dtype = tr.F.dtype.type
        else:
            tr = fk.Transition(*self._navigation_blocks(phi_si))
            np_dtype = tr.A.dtype.type
        B, n, m = z.shape
        tiles = -(-B // fk.LANES)
        first = self._tiles is None and self._V is None
        if self._tiles is None:
            V = np.zeros((B, m), np_dtype) if self._V is None else self._V.numpy()
            self._tiles = fk.FilterState(*(fk.to_tiles(a, tiles)
                                           for a in (self._x.numpy(), self._C.numpy(), V)))
        zt = np.ascontiguousarray(z.numpy())  # read trajectory first, as the outputs are written
        # the outputs, trajectory first, padding lanes included (sliced off below: no copy),
        # written by the kernel in float64 SI (what :meth:`_output` makes of the other paths')
        pad = tiles * fk.LANES
        out = fk.FilterOutputs(theta=np.empty((pad, n, 12)), gamma=np.empty((pad, n, m)),
                               svar=np.empty((pad, n, m)), nis=np.empty((pad, n)),
                               fading=np.empty((pad, n)),
                               pvar=np.empty((pad, n if keep_theta_var else 1, 12)),
                               keep_pvar=keep_theta_var, failed=np.zeros((tiles, fk.LANES), np.int8),
                               resets=np.zeros((tiles, fk.LANES), np.int64))
        numba.set_num_threads(kernel_threads())
        if self.form == "square_root":
            driven = torch.nonzero(self.q_diag > 0).flatten()
            fk.run_tiles_sqrt(tr, self._kernel_model(np_dtype), driven.numpy().astype(np.uint64),
                              self.q_diag.sqrt().numpy().astype(np_dtype), zt, self._tiles,
                              first, out)
        else:
            fk.run_tiles(tr, self._kernel_model(np_dtype), zt, self._tiles, first, out)
        self.variance_resets += torch.from_numpy(fk.from_tiles(out.resets, B).copy())
        if bool(fk.from_tiles(out.failed, B).any()):
            raise FloatingPointError("innovation covariance S lost positive definiteness")
        self.n_steps += n
        t = lambda arr: torch.from_numpy(arr[:B])  # noqa: E731
        return FilterOutput(t(out.theta), t(out.gamma), t(out.fading),
                            t(out.pvar) if keep_theta_var else None, t(out.svar), t(out.nis))


__all__ = ["VARIANTS", "FORMS", "OBS_SCALE", "unseen_bias_sums", "resolve_form", "FilterSettings",
           "initial_covariance_diag", "process_noise_diag", "StrongTrackingFilter"]
