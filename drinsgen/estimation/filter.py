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

Two forms of P (``filter.form``): ``covariance`` carries P itself
(:mod:`.covariance_form`), ``square_root`` its upper-triangular factor U (P = U Uᵀ),
propagated and updated by orthogonal triangularisations (:mod:`.square_root_form`), so that
P is positive semi-definite by construction and S ≥ R in any precision; ``auto`` takes the
square-root form in float32 and the covariance form, up to twice as fast, in float64.  Two
implementations of each form: the equations in eager PyTorch (the specification, the test
oracle and the GPU path) and the compiled CPU kernels of :mod:`drinsgen.kernels.filter`
(:mod:`.filter_kernel`, tested against them).  The filter holds the model and is given one
of the four (:class:`~.forms.FilterForm`, chosen once for a run by
:mod:`drinsgen.implementation`), which carries the state and steps it.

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

from ..model import earth
from ..model.batched import matmul
from ..model.imu import ImuGrade, random_walk_variance_si
from ..model.limits import require_positive
from ..model.nominal import NominalModel
from ..model.observation import MINUS, N_OBS, PLUS, selection_matrix
from ..model.sensors import STATE_INDEX
from ..model.units import ARCSEC, DPH, UG
from .covariance_form import CovarianceForm
from .forms import FilterForm, FilterOutput, StateField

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


def unseen_bias_sums(nominal: NominalModel, settings: FilterSettings,
                     form_type: type[FilterForm] = CovarianceForm) -> tuple:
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
    nominal : NominalModel
        The run's nominal model.
    settings : FilterSettings
        The filter's (P₀).
    form_type : type of FilterForm
        The covariance form that runs the recursion (the run's backend: eager and compiled
        agree to 10⁻¹², so the answer is the same; it is found once per nominal model and
        P₀ in a process).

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
        horizon = NominalModel(sc, nominal.device, nominal.transitions)
        kf = StrongTrackingFilter(replace(settings, variant="kf", bias_walk_scale=0.0,
                                          form="covariance"), horizon, 1, torch.float64,
                                  horizon.device, form_type=form_type)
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
        # variant and form are choices: the schema's enums check them (drinsgen.schema), and
        # the form again where it is resolved (drinsgen.implementation)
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


class StrongTrackingFilter:
    """Batched KF/STF/RN-STF on the joint model: the navigation computer's model of the
    errors (Φ's basis, H, Q, R, P₀, Λ) and one form that carries the state and steps it.

    Parameters
    ----------
    settings : FilterSettings
        The variant, the fading's ρ and β, P₀, the bias walk scale (``form`` is read by
        the configuration, which chooses ``form_type``; the filter does not read it).
    nominal : NominalModel
        The navigation computer's model: the IMU grade's noise for Q, the observation's σ
        for R, the time step and latitude.
    batch : int
        B, the trajectories filtered at once.
    dtype : torch.dtype
        The filter's arithmetic (float64 or float32); the state lives in scaled
        coordinates in it.
    device : str or torch.device
    weights : (9,), optional
        Λ² for the rnstf variant (:func:`~drinsgen.estimation.calibration.calibrate_normalisation`).
    form_type : type of FilterForm
        The implementation of the step (covariance or square-root form, eager or compiled;
        :mod:`drinsgen.implementation` chooses it for a run); default the eager covariance
        form, the reference.
    rows : sequence of int, optional
        The observation components used (default all nine; the observability analysis
        uses the velocity-position subset "VP").
    """

    def __init__(self, settings: FilterSettings, nominal: NominalModel, batch: int,
                 dtype=torch.float64, device="cpu", weights=None,
                 form_type: type[FilterForm] = CovarianceForm, rows=None):
        if settings.form not in ("auto", form_type.name):
            raise ValueError(f"filter.form: {settings.form!r}, but the filter was given the "
                             f"{form_type.name} form; allowed: auto or {form_type.name} (the "
                             "configuration chooses the form: drinsgen.implementation)")
        self.settings = settings
        sc = nominal.s
        grade, dt_s, latitude_rad = sc.imu, sc.dt_s, math.radians(sc.motion.latitude_deg)
        obs_sigma_si = nominal.obs_sigma_si
        self.dtype, self.device = dtype, torch.device(device)
        opts = dict(dtype=dtype, device=self.device)
        self.d = torch.as_tensor(STATE_SCALE, dtype=torch.float64, device=self.device)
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
        #: the plain Kalman filter never fades
        self.fades = settings.variant != "kf"
        # the bias sums the fading leaves alone (none with the default rotation offset)
        self.unseen = unseen_bias_sums(nominal, settings, form_type.covariance_form) if self.fades else ()
        pi = torch.zeros(30, 30, dtype=torch.float64)
        for k in self.unseen:
            e = torch.zeros(30, dtype=torch.float64)
            e[N_NAV2 + k] = e[N_NAV2 + 6 + k] = 1.0 / math.sqrt(2.0)
            pi += torch.outer(e, e)
        #: (30, 30) Π_E, the projector on the unseen bias sums (y basis)
        self.unseen_projector = pi.to(**opts)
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
        p0_y = matmul(matmul(self.t, torch.diag(p0)), self.t.T)
        #: the implementation of the step, which carries the state (x, C, V)
        self.form = form_type(self, p0_y, batch)

    # The state: x (B, 30), C (B, 30, 30) (P itself, or its upper-triangular factor U in the
    # square-root form) and the fading auxiliaries V (B, m) (None before the first step),
    # held by the form (a compiled form keeps them in its lane tiles between chunks).
    x = StateField()
    C = StateField()
    V = StateField()

    @property
    def P(self) -> torch.Tensor:
        """(B, 30, 30) the covariance in the scaled y basis: the filter's own in the
        covariance form; U Uᵀ formed in float64 in the square-root form."""
        return self.form.covariance(self.C)

    def scaled_transition(self, phi_si: torch.Tensor, dtype=None) -> torch.Tensor:
        """Φ_y = T D⁻¹ Φ D Tᵀ: the transition in the filter's scaled y basis (D the states'
        scales, T the sum-difference basis of the two systems).

        Parameters
        ----------
        phi_si : (n, 30, 30) float64
            Φ_k in SI, in the joint-state order.
        dtype : torch.dtype, optional
            The result's dtype; default the filter's.

        Returns
        -------
        (n, 30, 30): Φ_y.
        """
        phi_s = phi_si.to(self.device) * self.d.unsqueeze(0) / self.d.unsqueeze(1)
        return (self.t @ phi_s @ self.t.T).to(dtype or self.dtype)

    def covariance_si(self) -> torch.Tensor:
        """(B, 30, 30) float64 P in SI, in the original joint-state order."""
        p = self.t.T @ self.P.double() @ self.t
        return p * self.d.unsqueeze(-1) * self.d.unsqueeze(-2)

    def run(self, phi_si: torch.Tensor, z_si: torch.Tensor, keep_theta_var: bool = False) -> FilterOutput:
        """Filter one chunk of n steps for the whole batch (eqs. 13-18).

        Parameters
        ----------
        phi_si : (n, 30, 30) float64
            Φ_k in SI, shared by the batch (the nominal model's).
        z_si : (B, n, 9)
            The observations in SI (the rows the filter uses are picked here).
        keep_theta_var : bool
            Also return the variances of θ̂.

        Returns
        -------
        FilterOutput
            θ̂ (B, n, 12) in SI (rad/s, m/s²; sensor order), the innovations γ (B, n, m) in
            SI, the fading factors λ (B, n), the diagonal of S and γᵀ S⁻¹ γ and, if asked,
            θ̂'s variances (B, n, 12), all float64; the state (x, P, V) carries over to the
            next chunk.
        """
        z = z_si.to(self.device)
        if not self._all_rows:  # a subset of the rows (a copy; all of them need none)
            z = z[..., self.obs_rows]
        z = (z / self.dz).to(self.dtype)
        out = self.form.run(phi_si, z, keep_theta_var)
        self.n_steps += z.shape[1]
        return out


__all__ = ["VARIANTS", "FORMS", "OBS_SCALE", "unseen_bias_sums", "FilterSettings",
           "initial_covariance_diag", "process_noise_diag", "FilterOutput", "StrongTrackingFilter"]
