"""The square-root form of the filter: P carried as its upper-triangular factor U.

P = U Uᵀ stays symmetric positive semi-definite by construction and S = H P⁻ Hᵀ + R ≥ R in
any precision.  Both products are orthogonal triangularisations of a pre-array (the array
algorithms of Kailath, Sayed and Hassibi, *Linear Estimation*, § 12.3), so every number
stays within the range of U, half the decades of P.  :meth:`SquareRootForm.step` is the
specification of the compiled kernel
(:class:`~drinsgen.estimation.filter_kernel.CompiledSquareRoot`).
"""

from __future__ import annotations

import torch

from ..model.batched import matvec
from .covariance_form import CovarianceForm
from .forms import FilterForm


def upper_triangular_factor(a: torch.Tensor) -> torch.Tensor:
    """The upper-triangular U with a non-negative diagonal and U Uᵀ = A Aᵀ.

    An orthogonal triangularisation of the pre-array A from the right (A Θ = [U 0]), done as
    the QR decomposition of (J A)ᵀ with J the exchange matrix: (J A)ᵀ = Q R gives
    A Aᵀ = J Rᵀ R J, so U = J Rᵀ J.  U is unique (the Cholesky factor of A Aᵀ in reversed
    order), so any orthogonal triangularisation, the compiled kernel's Householder sweep
    included, gives the same U to rounding.

    Parameters
    ----------
    a : (B, n, k), k ≥ n
        The pre-array.

    Returns
    -------
    (B, n, n): U, upper triangular, diagonal ≥ 0.
    """
    r = torch.linalg.qr(a.flip(-2).transpose(-1, -2), mode="r").R
    u = r.transpose(-1, -2).flip(-2, -1)
    sign = torch.where(torch.diagonal(u, dim1=-2, dim2=-1) < 0, -1.0, 1.0).to(u.dtype)
    return u * sign.unsqueeze(-2)


def upper_cholesky(p: torch.Tensor) -> torch.Tensor:
    """U upper triangular with U Uᵀ = P.

    Parameters
    ----------
    p : (…, n, n)
        Symmetric positive definite.

    Returns
    -------
    (…, n, n): U.
    """
    return torch.linalg.cholesky(p.flip(-2, -1)).flip(-2, -1)


class SquareRootForm(FilterForm):
    """U (B, 30, 30), P = U Uᵀ, in eager PyTorch (see :class:`FilterForm`)."""

    name = "square_root"
    covariance_form = CovarianceForm

    def initial(self, p0: torch.Tensor) -> torch.Tensor:
        """U₀, upper triangular with U₀ U₀ᵀ = P₀ (:func:`upper_cholesky`).

        Parameters
        ----------
        p0 : (30, 30) float64
            P₀ in the filter's scaled y basis.
        """
        return upper_cholesky(p0)

    def covariance(self, c: torch.Tensor) -> torch.Tensor:
        """U Uᵀ formed in float64 (the product in float32 would round the smallest
        variances away, 13 decades below the largest), symmetrised.

        Parameters
        ----------
        c : (B, 30, 30)
            The carried U.

        Returns
        -------
        (B, 30, 30) float64: P.
        """
        c = c.double()
        p = c @ c.transpose(-1, -2)
        return 0.5 * (p + p.transpose(-1, -2))

    def step(self, f, x, U, V, z):
        """One step of the square-root form for the whole batch: the filter of
        :meth:`CovarianceForm.step <drinsgen.estimation.covariance_form.CovarianceForm.step>`
        with P carried as U.

        Parameters
        ----------
        f : (30, 30)
            Φ_y.
        x : (B, 30)
            The state estimate.
        U : (B, 30, 30)
            Upper triangular, P = U Uᵀ.
        V : (B, m) or None
            The fading auxiliaries' diagonal.
        z : (B, m)
            The scaled observation.

        Returns
        -------
        x, U, V, γ, λ, diag S and γᵀ S⁻¹ γ, as the covariance form returns them.
        """
        filt = self.filter
        B, m = x.shape[0], z.shape[-1]
        # x⁻ = Φ x
        x = matvec(f, x)
        # Φ U, a factor of Φ P Φᵀ
        FU = f @ U
        # γ = z − H x⁻
        gamma = z - matvec(filt.h, x)
        lam = None
        if filt.fades:
            # M = H Φ P Φᵀ Hᵀ: its diagonal is the squared row norms of H Φ U
            HFU = filt.h @ FU
            m_diag = (HFU * HFU).sum(-1)
            # V_k = (ρ V_{k-1} + γγᵀ) / (1 + ρ),  λ = max(1, tr N / tr M)   (eq. 14)
            lam, V = self.fading(V, gamma, m_diag)
            if filt.unseen:
                # S Φ U, a factor of S Φ P Φᵀ S (no fading along the unseen sums)
                FU = self.fading_matrix(lam) @ FU
            else:
                # √λ Φ U, a factor of λ Φ P Φᵀ                                (eq. 13)
                FU = lam.sqrt().view(-1, 1, 1) * FU
        # U⁻ U⁻ᵀ = P⁻ = λ Φ P Φᵀ + Q:  [√λ Φ U, Q^½] Θ = [U⁻, 0]
        U_pred = upper_triangular_factor(torch.cat([FU, filt.q_sqrt.expand(B, -1, -1)], -1))
        # [[U⁻, 0], [H U⁻, R^½]] Θ = [[U, K̄], [0, S^½]]:  S = S^½ S^½ᵀ, K̄ = P⁻ Hᵀ S^-½ᵀ,
        # U Uᵀ = P⁻ − K̄ K̄ᵀ = P⁻ − P⁻ Hᵀ S⁻¹ H P⁻
        pre = torch.zeros(B, 30 + m, 30 + m, dtype=x.dtype, device=x.device)
        pre[:, :30, :30] = U_pred
        pre[:, 30:, :30] = filt.h @ U_pred
        pre[:, 30:, 30:] = torch.diag(filt.r.sqrt())
        post = upper_triangular_factor(pre)
        U, k_bar, s_half = post[:, :30, :30], post[:, :30, 30:], post[:, 30:, 30:]
        # ν = S^-½ γ, so that γᵀ S⁻¹ γ = νᵀ ν
        nu = torch.linalg.solve_triangular(s_half, gamma.unsqueeze(-1), upper=True).squeeze(-1)
        # x = x⁻ + K γ = x⁻ + K̄ ν
        x = x + (k_bar @ nu.unsqueeze(-1)).squeeze(-1)
        return x, U.contiguous(), V, gamma, lam, (s_half * s_half).sum(-1), (nu * nu).sum(-1)

    def repair(self, U):
        """The variance ceiling, P ← diag(c) P diag(c): a scaling of U's rows.

        Parameters
        ----------
        U : (B, 30, 30)

        Returns
        -------
        U : (B, 30, 30) and diag P (B, 30).
        """
        ceiling = self.filter.ceiling
        diag = (U * U).sum(-1)
        if bool((diag > ceiling).any()):
            U = U * torch.sqrt(torch.clamp(ceiling / diag, max=1.0)).unsqueeze(-1)
            diag = (U * U).sum(-1)
        return U, diag


__all__ = ["upper_triangular_factor", "upper_cholesky", "SquareRootForm"]
