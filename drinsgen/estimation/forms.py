"""What the four implementations of the filter's step share: the chunk loop of the eager
forms, the fading factor, and the state they carry between chunks.

A filter (:class:`~drinsgen.estimation.filter.StrongTrackingFilter`) holds the model (Φ's
basis, H, Q, R, P₀, Λ) and one *form*, which owns the state and steps it: P itself
(:class:`~drinsgen.estimation.covariance_form.CovarianceForm`) or its upper-triangular
factor U (:class:`~drinsgen.estimation.square_root_form.SquareRootForm`), each written out
in eager PyTorch (the specification, the test oracle and the GPU path) and compiled
(:mod:`drinsgen.estimation.filter_kernel`, the door to :mod:`drinsgen.kernels.filter`).
Which of the four runs is chosen once for a run (:mod:`drinsgen.implementation`); the
filter never asks again.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..model.batched import rowdot


@dataclass
class FilterOutput:
    """Per-step outputs of one chunk (SI, float64)."""

    theta: torch.Tensor  # (B, n, 12) estimated biases in the sensor order, SI
    residual: torch.Tensor  # (B, n, 9) innovation γ_k, SI
    fading: torch.Tensor  # (B, n) λ_k
    theta_var: torch.Tensor | None = None  # (B, n, 12) variance of θ̂ in SI, if asked
    innovation_var: torch.Tensor | None = None  # (B, n, 9) diagonal of S_k, SI²
    nis: torch.Tensor | None = None  # (B, n) normalised innovation squared γ_kᵀ S_k⁻¹ γ_k


class StateField:
    """An attribute of the filter's state (x, C or V), held by its form in
    ``_x``, ``_C``, ``_V``: reading or setting it first brings the state back into tensors
    (:meth:`FilterForm.release`; a compiled form keeps it in its lane tiles between chunks).
    On a :class:`FilterForm` it is the form's own; on the filter, its form's."""

    def __set_name__(self, owner, name):
        self.slot = "_" + name

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        form = getattr(obj, "form", obj)  # the filter holds its state in its form
        form.release()
        return getattr(form, self.slot)

    def __set__(self, obj, value):
        form = getattr(obj, "form", obj)
        form.release()
        setattr(form, self.slot, value)


class FilterForm:
    """One way of carrying P and stepping the filter, bound to one filter.

    Parameters
    ----------
    filt : StrongTrackingFilter
        The filter whose model (h, r, q, the fading's settings, the ceiling) the steps use.
    p0 : (30, 30) float64
        P₀ in the filter's scaled y basis.
    batch : int
        B, the trajectories filtered at once.

    The state is x (B, 30), C (B, 30, 30) (P, or its factor U) and the fading auxiliaries
    V (B, m) (None before the first step), in the filter's dtype.
    """

    #: the form's name, as ``filter.form`` gives it and the shards record it
    name = ""
    #: the implementation's backend (:mod:`drinsgen.backend`)
    backend = "torch"
    #: this backend's covariance form (the unseen bias sums' recursion runs in it)
    covariance_form: type = None

    def __init__(self, filt, p0: torch.Tensor, batch: int):
        self.filter = filt
        opts = dict(dtype=filt.dtype, device=filt.device)
        self._x = torch.zeros(batch, 30, **opts)
        self._C = self.initial(p0).to(filt.dtype).expand(batch, 30, 30).clone()
        self._V = None

    # the state, read and set through release (a compiled form keeps it in its own layout
    # between chunks and converts it back first)
    x = StateField()
    C = StateField()
    V = StateField()

    def release(self) -> None:
        """Bring the state back into tensors (the eager forms hold it there already)."""

    def initial(self, p0: torch.Tensor) -> torch.Tensor:
        """The carried C for P₀: P₀ itself, or its upper-triangular factor.

        Parameters
        ----------
        p0 : (30, 30) float64
            P₀ in the filter's scaled y basis.

        Returns
        -------
        (30, 30): C.
        """
        raise NotImplementedError

    def covariance(self, c: torch.Tensor) -> torch.Tensor:
        """P from the carried C.

        Parameters
        ----------
        c : (B, 30, 30)
            The carried C (P, or U with P = U Uᵀ).

        Returns
        -------
        (B, 30, 30): P in the scaled y basis.
        """
        raise NotImplementedError

    def step(self, f, x, c, V, z):
        """One step of the whole batch (eqs. 13-14 and the Kalman update; see the forms).

        Parameters
        ----------
        f : (30, 30)
            Φ_y, the transition in the scaled y basis.
        x : (B, 30)
            The state estimate.
        c : (B, 30, 30)
            The carried C (P or U).
        V : (B, m) or None
            The fading auxiliaries' diagonal, None before the first step.
        z : (B, m)
            The scaled observation.

        Returns
        -------
        x, C, V after the update, the innovation γ (B, m), the fading factor λ (B,) (None
        for the plain Kalman filter), diag S (B, m) and γᵀ S⁻¹ γ (B,).
        """
        raise NotImplementedError

    def repair(self, c):
        """The repairs after an update (the variance ceiling, …).

        Parameters
        ----------
        c : (B, 30, 30)
            The updated C.

        Returns
        -------
        C : (B, 30, 30) and diag P (B, 30).
        """
        raise NotImplementedError

    def fading(self, V, gamma, m_diag):
        """Suboptimal fading factor λ (B,) and the updated V diagonal (eq. 14).

        Parameters
        ----------
        V : (B, m) or None
            The auxiliaries' diagonal before this step (None: the first step).
        gamma : (B, m)
            γ_k, the scaled innovation.
        m_diag : (B, m)
            diag(H Φ P Φᵀ Hᵀ).

        Returns
        -------
        lam : (B,)
            λ = max(1, tr N / tr M), N = Λ (V − H Q Hᵀ − β R) Λ, M = Λ (H Φ P Φᵀ Hᵀ) Λ.
        V : (B, m)
            V_k = (ρ V_{k−1} + γγᵀ) / (1 + ρ), V_1 = γγᵀ (diagonals).
        """
        f = self.filter
        s = f.settings
        g2 = gamma * gamma
        V = g2 if V is None else (s.forgetting * V + g2) / (1.0 + s.forgetting)
        tr_n = rowdot(V - f.hqh - s.weakening * f.r, f.w)
        tr_m = rowdot(m_diag, f.w)
        return torch.clamp(tr_n / tr_m, min=1.0), V

    def fading_matrix(self, lam):
        """S = √λ I + (1 − √λ) Π_E: the fading's square root, λ on every direction but the
        unseen bias sums (their projector Π_E), which keep 1; S Φ P Φᵀ S replaces
        λ Φ P Φᵀ of eq. 13.

        Parameters
        ----------
        lam : (B,)
            The fading factors λ ≥ 1.

        Returns
        -------
        (B, 30, 30): S.
        """
        sl = lam.sqrt().view(-1, 1, 1)
        eye = torch.eye(30, dtype=lam.dtype, device=lam.device)
        return sl * eye + (1.0 - sl) * self.filter.unseen_projector

    def run(self, phi_si: torch.Tensor, z: torch.Tensor, keep_theta_var: bool) -> FilterOutput:
        """Filter one chunk of n steps, one eager step after the other.

        Parameters
        ----------
        phi_si : (n, 30, 30) float64
            Φ_k in SI, shared by the batch.
        z : (B, n, m)
            The scaled observations, in the filter's dtype.
        keep_theta_var : bool
            Also return θ̂'s variances.

        Returns
        -------
        FilterOutput
            The chunk's outputs in float64 SI (:func:`outputs_si`); the state (x, C, V)
            carries over to the next chunk.
        """
        filt = self.filter
        phi = filt.scaled_transition(phi_si)
        B, n, m = z.shape
        opts = dict(dtype=filt.dtype, device=filt.device)
        xs = torch.empty(B, n, 30, **opts)
        gammas = torch.empty(B, n, m, **opts)
        fading = torch.ones(B, n, **opts)
        svar = torch.empty(B, n, m, **opts)
        nis = torch.empty(B, n, **opts)
        pd = torch.empty(B, n, 12, **opts) if keep_theta_var else None
        x, C, V = self.x, self.C, self.V
        for j in range(n):
            x, C, V, gamma, lam, svar[:, j], nis[:, j] = self.step(phi[j], x, C, V, z[:, j])
            C, diag = self.repair(C)
            xs[:, j] = x
            gammas[:, j] = gamma
            if lam is not None:
                fading[:, j] = lam
            if keep_theta_var:
                pd[:, j] = diag[:, filt.theta_index]
        self.x, self.C, self.V = x, C, V
        return outputs_si(filt, xs[..., filt.theta_index], gammas, fading, pd, svar, nis)


def outputs_si(filt, theta, gammas, fading, pvar, svar, nis) -> FilterOutput:
    """The scaled outputs of one chunk in float64 SI, in new tensors (the compiled kernel
    writes them so): θ̂ = D_θ θ̂_y, γ = D_z γ_y, and the variances by the squares.

    Parameters
    ----------
    filt : StrongTrackingFilter
        The filter (``theta_scale`` (12,), ``dz`` (m,)).
    theta : (B, n, 12)
        θ̂ in the scaled basis, sensor order.
    gammas : (B, n, m)
        The scaled innovations.
    fading : (B, n)
        λ_k.
    pvar : (B, n, 12) or None
        θ̂'s scaled variances, if kept.
    svar : (B, n, m)
        diag S_k, scaled.
    nis : (B, n)
        γ_kᵀ S_k⁻¹ γ_k (dimensionless, the same in any basis).

    Returns
    -------
    FilterOutput
    """
    theta = theta.double() * filt.theta_scale
    residual = gammas.double() * filt.dz
    theta_var = pvar.double() * filt.theta_scale ** 2 if pvar is not None else None
    return FilterOutput(theta, residual, fading.to(torch.float64, copy=True), theta_var,
                        svar.double() * filt.dz ** 2, nis.double())


__all__ = ["FilterOutput", "StateField", "FilterForm", "outputs_si"]
