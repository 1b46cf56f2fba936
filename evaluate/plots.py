"""Figures of an evaluation (matplotlib, non-interactive)."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drinsgen.io.definitions import SENSOR_NAMES  # noqa: E402


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def roc_figure(curves: dict[str, dict], path: str, title="ROC over the diagnosis threshold"):
    """``curves``: label → roc dict (fpr, tpr, auc, operating_point)."""
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    for label, c in curves.items():
        if not c.get("fpr"):
            continue
        ax.plot(c["fpr"], c["tpr"], label=f"{label} (AUC {c['auc']:.3f})")
        op = c["operating_point"]
        if op["fpr"] is not None and op["tpr"] is not None:
            ax.plot(op["fpr"], op["tpr"], "o", color=ax.lines[-1].get_color())
    ax.plot([0, 1], [0, 1], ":", color="grey", lw=0.8)
    ax.set_xlabel("false-alarm probability (runs with an alarm before onset)")
    ax.set_ylabel("detection probability (fault runs)")
    ax.set_title(title + "\n(dot: the dataset's own threshold)", fontsize=9)
    ax.set_xlim(-0.01, 1.01)
    ax.set_ylim(-0.01, 1.01)
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, path)


def delay_figure(r: dict, path: str):
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    for ax, (kind, sel, unit) in zip(axes, [("gyro", r["sensor"] < 6, "deg/h"),
                                             ("accelerometer", r["sensor"] >= 6, "µg")]):
        m = sel & r["fault"] & r["detected"]
        mags = sorted(set(r["magnitude"][sel & r["fault"]].tolist()))
        data = [(r["post_time"] - r["onset"])[m & (r["magnitude"] == g)] for g in mags]
        if mags:
            ax.boxplot([d if len(d) else [np.nan] for d in data], tick_labels=[f"{g:g}" for g in mags])
            missed = [int(((sel & r["fault"] & ~r["detected"]) & (r["magnitude"] == g)).sum()) for g in mags]
            for k, mi in enumerate(missed):
                if mi:
                    ax.annotate(f"{mi} missed", (k + 1, ax.get_ylim()[1]), ha="center", va="top", fontsize=7)
        ax.set_xlabel(f"fault magnitude ({unit})")
        ax.set_ylabel("detection delay (s)")
        ax.set_title(kind)
    return _save(fig, path)


def confusion_figure(conf: dict, path: str):
    mat = np.asarray(conf["matrix"])
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    im = ax.imshow(mat, cmap="Blues")
    ax.set_xticks(range(len(conf["labels"])), conf["labels"], rotation=70, fontsize=7)
    ax.set_yticks(range(len(conf["labels"])), conf["labels"], fontsize=7)
    for i in range(mat.shape[0]):
        for j in range(mat.shape[1]):
            if mat[i, j]:
                ax.text(j, i, mat[i, j], ha="center", va="center", fontsize=6,
                        color="white" if mat[i, j] > mat.max() / 2 else "black")
    ax.set_xlabel("isolated sensor (first confirmed alarm)")
    ax.set_ylabel("true faulty sensor")
    fig.colorbar(im, ax=ax, shrink=0.7)
    return _save(fig, path)


def budget_figure(b: dict, path: str, threshold: float):
    fig, ax = plt.subplots(figsize=(5.5, 4))
    th = np.asarray(b["threshold"])
    fa = np.array([np.nan if v is None else v for v in b["runs_with_alarm_per_hour"]], dtype=float)
    ax.loglog(th, np.maximum(fa, 1e-7), label="false alarms per fault-free hour")
    ax.axvline(threshold, ls="--", color="k", lw=0.8, label=f"dataset threshold {threshold:g}")
    ax.set_xlabel("threshold on d")
    ax.set_ylabel("runs with a false alarm / hour")
    det = [np.nan if v is None else v for v in b["detection_rate"]]
    ax2 = ax.twinx()
    ax2.semilogx(th, det, color="tab:green", label="detection rate")
    ax2.set_ylabel("detection rate", color="tab:green")
    ax2.set_ylim(0, 1.05)
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title("false-alarm budget", fontsize=9)
    return _save(fig, path)


def traces_figure(ds, r: dict, path: str, n_fault=3, n_free=2, threshold=100.0, runs=None):
    """Diagnosis functions of a few runs: the true sensor's d, the largest other one, the
    threshold and the onset."""
    if runs is None:
        runs = list(np.nonzero(r["fault"])[0][:n_fault]) + list(np.nonzero(~r["fault"])[0][:n_free])
    if not runs:
        return None
    d = ds.series("diagnosis/d", runs)
    t_h = ds.time_s / 3600.0
    fig, axes = plt.subplots(len(runs), 1, figsize=(8, 2.6 * len(runs) + 0.4), sharex=False, squeeze=False)
    for ax, run, dr in zip(axes[:, 0], runs, d):
        s = r["sensor"][run]
        if s >= 0:
            on = r["onset"][run] / 3600.0
            window = (t_h > on - 0.3) & (t_h < on + 1.0)
            others = np.delete(dr, s, axis=1).max(1)
            ax.semilogy(t_h[window], np.maximum(dr[window, s], 1e-3), label=f"d({SENSOR_NAMES[s]})")
            ax.semilogy(t_h[window], np.maximum(others[window], 1e-3), label="max of the others", lw=0.8)
            ax.axvline(on, color="r", lw=0.8, label="onset")
            if np.isfinite(r["post_time"][run]):
                ax.axvline(r["post_time"][run] / 3600.0, color="g", lw=0.8, ls="--", label="declared")
            ax.set_title(f"run {run}: {SENSOR_NAMES[s]} fault of {r['magnitude'][run]:g}", fontsize=8)
        else:
            ax.semilogy(t_h, np.maximum(dr.max(1), 1e-3), label="max over sensors", lw=0.8)
            ax.set_title(f"run {run}: fault-free", fontsize=8)
        ax.axhline(threshold, color="k", ls=":", lw=0.8, label="threshold")
        ax.set_ylabel("d")
        ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    axes[-1, 0].set_xlabel("time (h)")
    return _save(fig, path)


def all_figures(ds, r, m, folder, traces="summary") -> list[str]:
    os.makedirs(folder, exist_ok=True)
    h = float(r["h_ref"])
    out = [roc_figure({"all faults": m["roc"]["overall"], "gyro": m["roc"]["gyro"],
                       "accelerometer": m["roc"]["acc"]}, os.path.join(folder, "roc.png")),
           delay_figure(r, os.path.join(folder, "delay_vs_magnitude.png")),
           confusion_figure(m["confusion"], os.path.join(folder, "confusion.png")),
           budget_figure(m["false_alarm_budget"], os.path.join(folder, "false_alarm_budget.png"), h),
           traces_figure(ds, r, os.path.join(folder, "traces.png"), threshold=h)]
    if traces == "per_run":
        for run in np.nonzero(r["fault"])[0]:
            name = SENSOR_NAMES[r["sensor"][run]]
            out.append(traces_figure(ds, r, os.path.join(folder, f"trace_run{run:04d}_{name}.png"),
                                     threshold=h, runs=[run]))
    return [p for p in out if p]
