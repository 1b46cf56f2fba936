"""The covariance form of the filter: P itself, stepped by the equations as they read.

:meth:`CovarianceForm.step` is the specification that the compiled kernel
(:class:`~drinsgen.estimation.filter_kernel.CompiledCovariance`) is tested against, and
the device path.
"""

from __future__ import annotations

import torch

from ..model.batched import matvec
from .forms import FilterForm


class CovarianceForm(FilterForm):
    """P (B, 30, 30) carried as it is, in eager PyTorch (see :class:`FilterForm`)."""

    name = "covariance"

    def initial(self, p0: torch.Tensor) -> torch.Tensor:
        """P₀ itself.

        Parameters
        ----------
        p0 : (30, 30) float64
            P₀ in the filter's scaled y basis.
        """
        return p0

    def covariance(self, c: torch.Tensor) -> torch.Tensor:
        """P itself: the filter's own.

        Parameters
        ----------
        c : (B, 30, 30)
            The carried P.
        """
        return c

    def step(self, f, x, P, V, z):
        """One step of the filter for the whole batch, written as the equations read.

        Parameters
        ----------
        f : (30, 30)
            Φ_y, the transition in the scaled y basis (``scaled_transition``).
        x : (B, 30)
            The state estimate.
        P : (B, 30, 30)
            Its covariance.
        V : (B, m) or None
            The diagonal of the fading auxiliary matrix, None before the first step.
        z : (B, m)
            The scaled observation.

        Returns
        -------
        x, P, V after the update, the innovation γ (B, m), the fading factor λ (B,) (None for
        the plain Kalman filter), the diagonal of S (B, m) and the normalised innovation
        squared γᵀ S⁻¹ γ (B,).
        """
        filt = self.filter
        # x⁻ = Φ x
        x = matvec(f, x)
        # Φ P Φᵀ
        P0 = f @ P @ f.T
        # γ = z − H x⁻
        gamma = z - matvec(filt.h, x)
        lam = None
        if filt.fades:
            # M = H Φ P Φᵀ Hᵀ (its diagonal: only traces enter λ)
            m_diag = torch.diagonal(filt.h @ P0 @ filt.ht, dim1=-2, dim2=-1)
            # V_k = (ρ V_{k-1} + γγᵀ) / (1 + ρ),  λ = max(1, tr N / tr M)   (eq. 14)
            lam, V = self.fading(V, gamma, m_diag)
            if filt.unseen:
                # S Φ P Φᵀ S, S = √λ I + (1 − √λ) Π_E: no fading along the unseen sums
                S = self.fading_matrix(lam)
                P0 = S @ P0 @ S
            else:
                # λ Φ P Φᵀ                                                   (eq. 13)
                P0 = lam.view(-1, 1, 1) * P0
        # P⁻ = λ Φ P Φᵀ + Q
        P_pred = P0 + filt.q_mat
        # P⁻ Hᵀ
        pht = P_pred @ filt.ht
        # S = H P⁻ Hᵀ + R
        S = filt.h @ pht + torch.diag(filt.r)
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

    def repair(self, P):
        """The covariance form's repairs after an update: the variance ceiling, a variance
        reset where rounding has lost a variance, and symmetrisation.

        Parameters
        ----------
        P : (B, 30, 30)
            The updated covariance.

        Returns
        -------
        P : (B, 30, 30) and its diagonal (B, 30).
        """
        filt = self.filter
        diag = torch.diagonal(P, dim1=-2, dim2=-1)
        if bool((diag > filt.ceiling).any()):
            c = torch.sqrt(torch.clamp(filt.ceiling / diag, max=1.0))
            P = P * c.unsqueeze(-1) * c.unsqueeze(-2)
        lost = ~(torch.diagonal(P, dim1=-2, dim2=-1) > 0)  # see kernels.filter: variance reset
        if bool(lost.any()):
            filt.variance_resets += lost.any(-1).cpu().long()
            P = torch.where(lost.unsqueeze(-1) | lost.unsqueeze(-2), torch.zeros_like(P), P)
            P = P + torch.diag_embed(torch.where(lost, filt.ceiling, torch.zeros_like(filt.ceiling)))
        # without this, float32 loses positive definiteness within seconds of the start
        P = 0.5 * (P + P.transpose(-1, -2))
        return P, torch.diagonal(P, dim1=-2, dim2=-1)


CovarianceForm.covariance_form = CovarianceForm

__all__ = ["CovarianceForm"]
