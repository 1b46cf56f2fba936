"""Observability degree of the bias states (paper eq. 10 and Fig. 1).

η_k(i) = P_0(i,i) / P_k(i,i): how many times the filter has shrunk the variance of state i.
Above 10 counts as well observable.  The covariance of a Kalman filter does not depend on
the measurements, so the analysis runs the KF covariance recursion alone (λ ≡ 1, biases as random constants)
for two observation sets:

* ``VP``: velocity and position differences plus the two heights (rows 3–8);
* ``AVP``: the attitude difference added (all 9 rows).

Outputs: ``observability.csv`` (time and η of system 1's six biases for both sets) and
``observability.png`` (the paper's six panels).
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import replace

import numpy as np
import torch

from .config import RunConfig
from .estimation.filter import StrongTrackingFilter, initial_covariance_diag
from .model.nominal import NominalModel
from .model.sensors import STATE_INDEX

SETS = {"VP": (3, 4, 5, 6, 7, 8), "AVP": tuple(range(9))}
BIASES = ("gyro1_x", "gyro1_y", "gyro1_z", "acc1_x", "acc1_y", "acc1_z")
#: columns of θ (sensor order) for system 1's biases
THETA_COLUMNS = (0, 1, 2, 6, 7, 8)


def observability_degree(rc: RunConfig, rows, every_s: float = 60.0):
    """(times (T,), η (T, 6)) for system 1's gyro drifts and accelerometer biases."""
    sc = rc.scenario
    # biases as random constants (no random walk), as in a covariance observability analysis
    settings = replace(rc.filter, variant="kf", bias_walk_scale=0.0)
    nominal = NominalModel(sc, rc.device, rc.implementation.transitions)
    filt = StrongTrackingFilter(settings, nominal, 1, torch.float64, rc.device,
                                form_type=rc.implementation.filter, rows=rows)
    p0 = initial_covariance_diag(settings, math.radians(sc.motion.latitude_deg))[list(STATE_INDEX)]
    stride = int(round(every_s / sc.dt_s))
    times, eta = [], []
    for chunk in nominal.chunks():
        z = torch.zeros(1, chunk.t_s.shape[0], 9, dtype=torch.float64, device=rc.device)
        out = filt.run(chunk.phi, z, keep_theta_var=True)
        k = chunk.k0 + 1 + np.arange(chunk.t_s.shape[0])
        keep = np.nonzero(k % stride == 0)[0]
        var = out.theta_var[0, keep][:, list(THETA_COLUMNS)].cpu().numpy()
        times.append(chunk.t_s[keep].cpu().numpy())
        eta.append(p0[list(THETA_COLUMNS)] / var)
    return np.concatenate(times), np.concatenate(eta)


def run_observability(rc: RunConfig, every_s: float = 60.0) -> dict:
    os.makedirs(rc.output_dir, exist_ok=True)
    results = {name: observability_degree(rc, rows, every_s) for name, rows in SETS.items()}
    t = results["AVP"][0]
    csv_path = os.path.join(rc.output_dir, "observability.csv")
    with open(csv_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time_s"] + [f"{s}_{b}" for s in SETS for b in BIASES])
        for k in range(len(t)):
            w.writerow([t[k]] + [f"{results[s][1][k, j]:.6g}" for s in SETS for j in range(6)])
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 3, figsize=(11, 6), sharex=True)
    for j, ax in enumerate(axes.flat):
        for s, style in (("VP", "--"), ("AVP", "-")):
            ax.semilogy(t / 3600.0, results[s][1][:, j], style, label=s)
        ax.axhline(10.0, color="grey", lw=0.7, ls=":")
        ax.set_title(f"observability of {BIASES[j]}", fontsize=9)
        ax.set_xlabel("filter time (h)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    png_path = os.path.join(rc.output_dir, "observability.png")
    fig.savefig(png_path, dpi=110)
    plt.close(fig)
    final = {s: {b: float(results[s][1][-1, j]) for j, b in enumerate(BIASES)} for s in SETS}
    first_above_10 = {s: {b: (float(t[np.argmax(results[s][1][:, j] > 10)])
                              if (results[s][1][:, j] > 10).any() else None)
                          for j, b in enumerate(BIASES)} for s in SETS}
    return {"csv": csv_path, "png": png_path, "final": final, "first_above_10_s": first_above_10}


__all__ = ["observability_degree", "run_observability", "SETS"]
