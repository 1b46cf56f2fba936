"""The nominal model's transition matrices Φ_k formed by their compiled kernel.

:func:`drinsgen.model.error_model.joint_transitions` is the reference (eager PyTorch, the
specification and test oracle, and the path on a GPU); :func:`joint_transitions_compiled`
forms the same bits with :mod:`drinsgen.kernels.transition`.  The nominal model lies below
the kernels in the floor plan, so it is handed one of the two
(:class:`~drinsgen.model.nominal.NominalModel`'s ``transitions``), as chosen once for a run by
:mod:`drinsgen.implementation`.
"""

from __future__ import annotations

import torch

from ..model.error_model import N_JOINT


def joint_transitions_compiled(a: torch.Tensor, c_mean: torch.Tensor, dt_s: float) -> torch.Tensor:
    """Φ_k = blkdiag(Φ_1, Φ_2) of every step of a chunk, by the compiled kernel: the bits of
    :func:`~drinsgen.model.error_model.joint_transitions`.

    Parameters
    ----------
    a : (n, 9, 9) float64, CPU
        Navigation matrix A at each step's middle, SI.
    c_mean : (2, n, 3, 3) float64, CPU
        Each system's C_s^n averaged over each step.
    dt_s : float
        Step length (s).

    Returns
    -------
    (n, 30, 30) float64: Φ_k from t_k to t_k + dt, SI, a new tensor.
    """
    from ..kernels.transition import form_transitions  # here: importing Numba costs 0.14 s

    if a.dtype != torch.float64 or c_mean.dtype != torch.float64:
        raise TypeError(f"joint_transitions_compiled: float64 A and C_s^n, got {a.dtype} and {c_mean.dtype}")
    phi = torch.empty(a.shape[0], N_JOINT, N_JOINT, dtype=torch.float64)
    form_transitions(a.contiguous().numpy(), c_mean.contiguous().numpy(), float(dt_s), phi.numpy())
    return phi


__all__ = ["joint_transitions_compiled"]
