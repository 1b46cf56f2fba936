"""Learning the residual normalisation Λ from a fault-free calibration run (paper eqs. 15-18).

The paper sets Λ from the residuals of a fault-free prior run so that, without fault, every
normalised residual component has about the same variance.  We run the plain Kalman filter
(λ ≡ 1, so Λ cannot influence its own calibration) on ``calibration_trajectories``
fault-free trajectories of the same scenario for ``calibration_h`` hours, drop the first
``calibration_skip_h`` hours (the P0 transient), and set

    Λ_i² = 1 / mean(γ_i²)        (scaled units of the filter)

The calibration trajectories use their own random namespace, so Λ is the same for every
shard and batch size of a dataset; it is stored in every shard and can be passed back in
(``filter.normalisation=[…]``) to reuse it.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import torch

from ..model.nominal import NominalModel
from .covariance_form import CovarianceForm
from .filter import OBS_SCALE, FilterSettings, StrongTrackingFilter


def calibrate_normalisation(nominal: NominalModel, truth, settings: FilterSettings,
                            dtype=torch.float64, device="cpu", form_type=None,
                            on_chunk=None) -> np.ndarray:
    """Weights Λ_i² = 1 / mean(γ_i²) for the rnstf variant (eqs. 15-18), from the residuals
    of the plain Kalman filter over the fault-free calibration trajectories that ``truth``
    simulates along ``nominal`` (both built for the calibration's duration by the caller;
    the residuals are all this function sees of them), the first ``calibration_skip_h``
    hours left out.

    Parameters
    ----------
    nominal : NominalModel
        The nominal model over the calibration's duration (its chunks' Φ_k).
    truth : TruthSimulator
        The calibration trajectories' truth (B = ``len(truth.indices)``), fault-free.
    settings : FilterSettings
        The filter's settings (its variant is replaced by ``kf``; ``calibration_skip_h``).
    dtype : torch.dtype
        The filter's arithmetic.
    device : str or torch.device
        Where the filter runs.
    form_type : type, optional
        The filter's form (the run's, :class:`~drinsgen.estimation.forms.FilterForm`);
        default the eager covariance form.
    on_chunk : callable, optional
        ``on_chunk(n_steps)``, called after every chunk (progress).

    Returns
    -------
    (9,) float64: Λ², in the filter's scaled units (γ / ``OBS_SCALE``).
    """
    filt = StrongTrackingFilter(replace(settings, variant="kf"), nominal, len(truth.indices),
                                dtype, device, form_type=form_type or CovarianceForm)
    dz = torch.as_tensor(OBS_SCALE, dtype=torch.float64, device=device)
    # Σ γ² per component as an exactly rounded sum of each chunk (math.fsum): a tensor
    # reduction adds in an order that depends on the CPU's vector width
    total, count = np.zeros(9), 0
    skip = settings.calibration_skip_h * 3600.0
    for chunk in nominal.chunks():
        _, z = truth.step_chunk(chunk, keep_truth=False)
        out = filt.run(chunk.phi, z)
        keep = chunk.t_s > skip
        if bool(keep.any()):
            g = out.residual[:, keep.to(out.residual.device)] / dz
            g2 = (g * g).reshape(-1, g.shape[-1]).cpu().numpy()
            total += np.array([math.fsum(g2[:, i]) for i in range(g2.shape[1])])
            count += g.shape[0] * g.shape[1]
        if on_chunk is not None:
            on_chunk(chunk.t_s.shape[0])
    return count / total


__all__ = ["calibrate_normalisation"]
