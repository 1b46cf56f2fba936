"""Figures of an evaluation (matplotlib, non-interactive)."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drinsgen.io.definitions import MAGNITUDE_UNITS as KIND_UNITS  # noqa: E402
from drinsgen.io.definitions import SENSOR_NAMES, is_gyro  # noqa: E402

if TYPE_CHECKING:
    from .metrics import RunTable


def _save(fig, path, rect=(0, 0, 1, 1)):
    fig.tight_layout(rect=rect)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def roc_figure(curves: dict[str, dict], path: str, title="ROC on time-matched windows"):
    """``curves``: label → a window ROC (:func:`~drinsgen.evaluate.protocol.window_roc`: fpr,
    tpr, auc, operating_point).  A label without a curve is listed, not dropped."""
    fig, ax = plt.subplots(figsize=(5.8, 4.8))
    missing = []
    for label, c in curves.items():
        if not c.get("fpr"):
            missing.append(label)
            continue
        ax.plot(c["fpr"], c["tpr"], label=f"{label} (AUC {c['auc']:.3f})")
        op = c.get("operating_point") or {}
        if op.get("fpr") is not None and op.get("tpr") is not None:
            ax.plot(op["fpr"], op["tpr"], "o", color=ax.lines[-1].get_color())
    ax.plot([0, 1], [0, 1], ":", color="grey", lw=0.8, label="chance (a clock)")
    ax.set_xlabel("false-alarm probability\n(windows of H of runs fault-free there, same times)", fontsize=8)
    ax.set_ylabel("detection probability (windows of H after the onset)", fontsize=8)
    note = f"\nno statistic per interval: {', '.join(missing)}" if missing else ""
    ax.set_title(f"{title}\n(threshold on the window maximum; dot: the detector's own threshold){note}",
                 fontsize=8)
    ax.set_xlim(-0.01, 1.01)
    ax.set_ylim(-0.01, 1.01)
    ax.legend(fontsize=7, loc="lower right")
    return _save(fig, path)


def delay_figure(r: RunTable, path: str, title: str):
    """Detection delays (first-alarm protocol) per fault magnitude, per sensor type, with the
    missed runs counted above each box."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.0))
    for ax, (kind, sel, unit) in zip(axes, [("gyro", r.fault_sensor < 6, "°/h"),
                                             ("accelerometer", r.fault_sensor >= 6, "µg")]):
        m = sel & r.fault & r.detected
        mags = sorted(set(r.fault_magnitude[sel & r.fault].tolist()))
        data = [r.delay_s[m & (r.fault_magnitude == g)] for g in mags]
        if mags:
            ax.boxplot([d if len(d) else [np.nan] for d in data], tick_labels=[f"{g:g}" for g in mags])
            missed = [int(((sel & r.fault & ~r.detected) & (r.fault_magnitude == g)).sum()) for g in mags]
            for k, mi in enumerate(missed):
                if mi:
                    ax.annotate(f"{mi} missed", (k + 1, ax.get_ylim()[1]), ha="center", va="top", fontsize=7)
        ax.set_xlabel(f"fault magnitude ({unit})")
        ax.set_ylabel("detection delay (s)")
        ax.set_title(kind, fontsize=9)
    fig.suptitle(title, fontsize=9)
    return _save(fig, path)


def confusion_figure(conf: dict, path: str, title: str):
    mat = np.asarray(conf["matrix"])
    fig, ax = plt.subplots(figsize=(6.5, 5.8))
    ax.set_title(title, fontsize=9)
    im = ax.imshow(mat, cmap="Blues")
    ax.set_xticks(range(mat.shape[1]), conf.get("column_labels", conf["labels"]), rotation=70, fontsize=7)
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


#: the units of ``labels/fault_magnitude`` for a gyro and an accelerometer, as printed
MAGNITUDE_UNITS = {True: "°/h", False: "µg"}
D_LABEL = "diagnosis function d"
D_CAPTION = ("d: the diagnosis function of each sensor (modified-Bayes statistic, dimensionless); "
             "an alarm is confirmed when d crosses the threshold (dotted). Fault runs are shown "
             "from 0.3 h before the onset (red) to 1 h after; green dashed: declared time.")


def fault_title(sensor: int, magnitude: float, kind: str = "step") -> str:
    """``gyro1_y fault of 0.1 °/h``, ``acc2_x fault of 2000 µg``; a kind other than a step
    is named, its magnitude in the kind's unit (``labels/fault_kind``'s
    ``magnitude_units``): ``gyro2_x sf_step fault of 1351 ppm``."""
    unit = KIND_UNITS.get(kind, KIND_UNITS["step"])[0 if is_gyro(sensor) else 1]
    unit = unit.replace("deg/h", MAGNITUDE_UNITS[True]).replace("ug", MAGNITUDE_UNITS[False])
    what = "fault" if kind == "step" else f"{kind} fault"
    return f"{SENSOR_NAMES[sensor]} {what} of {magnitude:g} {unit}"


def trace_runs(r: RunTable, n_free: int = 1, per_kind: int = 3) -> list[int]:
    """Runs worth a look: per sensor type (gyro, accelerometer), the first fault run of each
    magnitude (of the smallest, a middle and the largest when there are more than
    ``per_kind``), then ``n_free`` fault-free runs."""
    runs = []
    for sel in (r.fault_sensor < 6, r.fault_sensor >= 6):
        sel = sel & r.fault
        mags = sorted(set(np.abs(r.fault_magnitude[sel]).tolist()))
        if len(mags) > per_kind:
            mags = [mags[round(j * (len(mags) - 1) / (per_kind - 1))] for j in range(per_kind)]
        runs += [int(np.nonzero(sel & (np.abs(r.fault_magnitude) == g))[0][0]) for g in mags]
    return runs + [int(i) for i in np.nonzero(~r.fault)[0][:n_free]]


def traces_figure(ds, r: RunTable, path: str, threshold=100.0, runs=None):
    """Diagnosis functions of a few runs (:func:`trace_runs` unless ``runs``): the true
    sensor's d, the largest other one, the threshold, the onset and the declared time."""
    if runs is None:
        runs = trace_runs(r)
    if not runs:
        return None
    from .metrics import fault_kinds
    kinds = fault_kinds(ds)
    d = ds.series("diagnosis/d", runs)
    t_h = ds.time_s / 3600.0
    ncol = 2 if len(runs) > 2 else 1
    nrow = -(-len(runs) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(6.0 * ncol, 2.5 * nrow + 0.9), squeeze=False)
    for ax, run, dr in zip(axes.flat, runs, d):
        s = r.fault_sensor[run]
        if s >= 0:
            on = r.fault_time_s[run] / 3600.0
            window = (t_h > on - 0.3) & (t_h < on + 1.0)
            others = np.delete(dr, s, axis=1).max(1)
            ax.semilogy(t_h[window], np.maximum(dr[window, s], 1e-3), label="d of the faulty sensor")
            ax.semilogy(t_h[window], np.maximum(others[window], 1e-3), lw=0.8, color="tab:orange",
                        label="largest d of the other sensors")
            ax.axvline(on, color="r", lw=0.8, label="onset")
            if r.detected[run]:
                ax.axvline(r.time_s[run] / 3600.0, color="g", lw=0.8, ls="--", label="declared")
            ax.set_title(f"run {run}: {fault_title(s, r.fault_magnitude[run], kinds[run])}", fontsize=9)
        else:
            ax.semilogy(t_h, np.maximum(dr.max(1), 1e-3), lw=0.8, color="tab:purple",
                        label="largest d over the sensors")
            ax.set_title(f"run {run}: fault-free", fontsize=9)
        ax.axhline(threshold, color="k", ls=":", lw=0.8, label=f"threshold {threshold:g}")
        ax.set_ylabel(D_LABEL, fontsize=8)
        ax.set_xlabel("time since navigation start (h)", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(runs):]:
        ax.set_visible(False)
    handles = {}
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, (h, lab))
    fig.legend([h for h, _ in handles.values()], [lab for _, lab in handles.values()],
               loc="upper center", ncol=min(3, len(handles)), fontsize=8, frameon=False)
    fig.text(0.5, 0.005, f"{r.record.name} on {ds.name}. {D_CAPTION}", ha="center", va="bottom", fontsize=7.5,
             wrap=True)
    return _save(fig, path, rect=(0, 0.6 / fig.get_figheight(), 1, 1 - 0.55 / fig.get_figheight()))


def arl_delay_figure(detectors: dict[str, dict], path: str, title: str):
    """Operating characteristic (first-alarm protocol) of every detector with an operating
    curve: ARL to false alarm (h, log) against the mean delay of the detections within H,
    over the levels; the detectors without a curve are named on the figure.  None (no
    figure) when no detector has a curve."""
    drawn, missing = [], []
    for name, m in detectors.items():
        oc = m.get("operating_characteristic")
        pts = [(d, a) for d, a in zip(oc["mean_delay_s"], oc["arl_false_alarm_h"])
               if d is not None and a is not None] if oc else []
        (drawn if pts else missing).append((name, pts))
    if not drawn:
        return None
    fig, ax = plt.subplots(figsize=(6.0, 4.8))
    for name, pts in drawn:
        d, a = np.array(pts).T
        ax.semilogy(d, a, ".-", ms=3, label=name)
    ax.set_xlabel("mean detection delay (s; detections within H, first alarm)")
    ax.set_ylabel("ARL to false alarm (h; censored exponential MLE)")
    note = ("\nnot drawn (no operating curve or no finite point): " + ", ".join(n for n, _ in missing)) \
        if missing else ""
    ax.set_title(f"{title}\noperating characteristic over the threshold (first-alarm protocol)\n"
                 f"levels with no false alarm (ARL = ∞) are off the axis{note}", fontsize=7.5)
    ax.legend(fontsize=7)
    return _save(fig, path)


def matched_fa_figure(detectors: dict[str, dict], path: str, title: str):
    """The ranking quantity's curve: over the levels of each detector's statistic, the
    detection probability within H against the false-alarm probability of the time-matched
    windows (alarms raised in the window), with p* (the matched rate) and each detector's
    chosen level marked; a clock lies on the diagonal.  None when no detector has windows."""
    drawn = [(n, m) for n, m in detectors.items() if m.get("window_curve")]
    if not drawn:
        return None
    fig, ax = plt.subplots(figsize=(6.0, 4.8))
    target = None
    for name, m in drawn:
        c, fa = m["window_curve"], m["detection_at_false_alarm_rate"]
        order = np.argsort(c["fpr"])
        ax.plot(np.asarray(c["fpr"])[order], np.asarray(c["tpr"])[order], ".-", ms=2, lw=0.8,
                label=f"{name}: {100 * fa['detection_rate']:.1f} % at p*")
        ax.plot(fa["false_share"], fa["detection_rate"], "o", color=ax.lines[-1].get_color())
        target = fa["target_share"]
    ax.plot([0, 1], [0, 1], ":", color="grey", lw=0.8, label="chance (a clock)")
    if target is not None:
        ax.axvline(target, color="k", lw=0.8, ls="--", label=f"p* = {target:.3g}")
    ax.set_xscale("symlog", linthresh=1e-3)
    ax.set_xlim(0, 1.05)
    ax.set_ylim(-0.01, 1.01)
    ax.set_xlabel("false-alarm probability: an alarm raised in a time-matched fault-free window", fontsize=8)
    ax.set_ylabel("detection probability: an alarm raised within H after the onset", fontsize=8)
    ax.set_title(f"{title}\ndetection within H at a matched false-alarm rate (dot: the level the "
                 "leaderboard reads)", fontsize=8)
    ax.legend(fontsize=6.5, loc="lower right")
    return _save(fig, path)


def delay_by_magnitude_figure(detectors: dict[str, dict], path: str, title: str):
    """Mean detection delay (first-alarm protocol) per magnitude bin (geometric bin centre),
    one line per detector, its false-alarm rate in the legend; a delay of 0 s stays on the
    (symmetric-log) axis."""
    from matplotlib.ticker import NullFormatter
    fig, axes = plt.subplots(1, 2, figsize=(9.5, 4.2))
    drawn = set()
    for ax, (kind, unit) in zip(axes, (("gyro", "°/h"), ("acc", "µg"))):
        centres = set()
        for name, m in detectors.items():
            rows = [b for b in m.get("per_magnitude_bin", {}).get(kind, []) if b["delay_s"]["mean"] is not None]
            if rows:
                drawn.add(name)
                x = [np.sqrt(b["lo"] * b["hi"]) for b in rows]
                centres.update(x)
                fa = m.get("false_alarms_per_hour")
                rate = "–" if fa is None else f"{fa:.2g}"
                ax.plot(x, [b["delay_s"]["mean"] for b in rows], "o-", label=f"{name} ({rate} false alarms/h)")
        ax.set_xscale("log")
        ax.set_yscale("symlog", linthresh=10.0)
        ax.set_ylim(bottom=0.0)  # a delay is never negative: no mirrored half of the axis
        if centres:
            ticks = sorted(centres)
            ax.set_xticks(ticks, [f"{c:.4g}" for c in ticks])
            ax.xaxis.set_minor_formatter(NullFormatter())
        _label(ax, kind, f"|fault magnitude| ({unit}), bin centre", "mean detection delay (s)")
    missing = [n for n in detectors if n not in drawn]
    note = f"\nno detection within H: {', '.join(missing)}" if missing else ""
    fig.suptitle(f"{title}: delays of the detections within H (first alarm){note}", fontsize=9)
    return _save(fig, path)


def pairwise_figure(comparisons: dict, names: list[str], path: str, title: str):
    """Holm-adjusted p-values of the exact McNemar tests between every pair of detectors:
    detection within H at the matched false-alarm rate (left) and correct diagnosis (right,
    isolating detectors); a cell below α is a significant difference.  None without pairs."""
    if not comparisons.get("pairs"):
        return None
    tests = [("detection_at_fa", "detection within H at the matched rate"),
             ("correct_diagnosis", "correct diagnosis")]
    tests = [t for t in tests if any(t[0] in row for row in comparisons["pairs"])]
    n = len(names)
    fig, axes = plt.subplots(1, len(tests), figsize=(4.2 * len(tests) + 0.8, 0.45 * n + 2.6), squeeze=False)
    for k, (ax, (key, label)) in enumerate(zip(axes[0], tests)):
        mat = np.full((n, n), np.nan)
        for row in comparisons["pairs"]:
            if key in row and row[key].get("p_holm") is not None:
                i, j = names.index(row["a"]), names.index(row["b"])
                mat[i, j] = mat[j, i] = row[key]["p_holm"]
        im = ax.imshow(mat, cmap="RdYlGn", vmin=0, vmax=1)
        for i in range(n):
            for j in range(n):
                if np.isfinite(mat[i, j]):
                    ax.text(j, i, f"{mat[i, j]:.2g}" + ("*" if mat[i, j] < comparisons["alpha"] else ""),
                            ha="center", va="center", fontsize=6.5)
        ax.set_xticks(range(n), names, rotation=60, fontsize=7)
        ax.set_yticks(range(n), names if k == 0 else [], fontsize=7)  # the rows are the same
        ax.set_title(f"{label}\n(* Holm-adjusted p < {comparisons['alpha']:g})", fontsize=8)
    fig.colorbar(im, ax=list(axes[0]), shrink=0.7, label="p (Holm)")
    fig.suptitle(f"{title}: paired comparisons on the same runs (exact McNemar)", fontsize=9)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _label(ax, sensor_type: str, xlabel: str, ylabel: str) -> None:
    """Axis labels, the sensor type as title, and a legend when something is drawn."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title("gyro" if sensor_type == "gyro" else "accelerometer")
    if ax.lines:
        ax.legend(fontsize=7)


def detectability_figure(detectors: dict[str, dict], path: str, title: str = ""):
    """P(correct diagnosis) (P(detected) for a detection-only detector) against |magnitude|:
    per magnitude bin (markers) and the logistic fit over all bias kinds (line), one colour
    per detector, per sensor type."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    for ax, (stype, unit) in zip(axes, (("gyro", "°/h"), ("acc", "µg"))):
        for k, (name, m) in enumerate(detectors.items()):
            colour = f"C{k % 10}"
            key = "correct_diagnosis_rate" if m.get("isolates", True) else "detection_rate"
            rows = [b for b in m.get("per_magnitude_bin", {}).get(stype, []) if b[key] is not None]
            if rows:
                ax.semilogx([np.sqrt(b["lo"] * b["hi"]) for b in rows], [b[key] for b in rows], "o",
                            color=colour)
            fit = next((f for f in m.get("detectability", {}).get(stype, []) if f["kind"] == "all"), None)
            if fit and fit["slope_per_decade"] is not None:
                x = np.geomspace(*fit["range"], 100)
                m50 = fit["magnitude_50"]
                # σ(a (log10 x − log10 m50)); without an m50 inside the range, the markers only
                if m50 is not None:
                    ax.semilogx(x, 1 / (1 + np.exp(-fit["slope_per_decade"] * (np.log10(x) - np.log10(m50)))),
                                "-", color=colour, label=f"{name} (m50 {m50:.3g})")
                    continue
            if rows:
                ax.plot([], [], "o", color=colour, label=name)
        ax.set_ylim(-0.03, 1.03)
        _label(ax, stype, f"|fault magnitude| ({unit})", "P(correct diagnosis)")
    fig.suptitle(f"{title}: detectability (P(detected) for a detection-only detector)", fontsize=9)
    return _save(fig, path)


def detector_figures(detectors: dict[str, dict], folder: str, comparisons: dict | None = None,
                     dataset: str = "") -> list[str]:
    """The leaderboard's figures, every detector on each: ROC, detection at the matched
    false-alarm rate, operating characteristic, delay per magnitude, detectability and the
    paired comparisons (a figure with nothing to show is not written)."""
    os.makedirs(folder, exist_ok=True)
    out = [roc_figure({name: m["roc"]["overall"] for name, m in detectors.items()},
                      os.path.join(folder, "roc_detectors.png"), title=f"{dataset}: ROC on time-matched windows"),
           matched_fa_figure(detectors, os.path.join(folder, "detection_at_fa.png"), dataset),
           arl_delay_figure(detectors, os.path.join(folder, "arl_delay.png"), dataset),
           delay_by_magnitude_figure(detectors, os.path.join(folder, "delay_by_magnitude_detectors.png"), dataset),
           detectability_figure(detectors, os.path.join(folder, "detectability.png"), dataset)]
    if comparisons:
        out.append(pairwise_figure(comparisons, list(detectors), os.path.join(folder, "pairwise.png"), dataset))
    return [p for p in out if p]


def all_figures(ds, r: RunTable, m: dict, folder: str, traces="summary") -> list[str]:
    """The primary detector's figures (ROC per sensor type, delays, confusion, traces)."""
    os.makedirs(folder, exist_ok=True)
    who = f"{m['detector']} on {ds.name}"
    threshold = float(ds.thresholds[0])
    out = [roc_figure({"all faults": m["roc"]["overall"], "gyro": m["roc"]["gyro"],
                       "accelerometer": m["roc"]["acc"]}, os.path.join(folder, "roc.png"),
                      title=f"{who}: ROC on time-matched windows"),
           delay_figure(r, os.path.join(folder, "delay_vs_magnitude.png"), who),
           confusion_figure(m["confusion"], os.path.join(folder, "confusion.png"), f"{who}: first alarm"),
           traces_figure(ds, r, os.path.join(folder, "traces.png"), threshold=threshold)]
    if traces == "per_run":
        for run in np.nonzero(r.fault)[0]:
            name = SENSOR_NAMES[r.fault_sensor[run]]
            out.append(traces_figure(ds, r, os.path.join(folder, f"trace_run{run:04d}_{name}.png"),
                                     threshold=threshold, runs=[run]))
    return [p for p in out if p]


__all__ = ["roc_figure", "delay_figure", "confusion_figure", "MAGNITUDE_UNITS", "D_LABEL",
           "D_CAPTION", "fault_title", "trace_runs", "traces_figure", "arl_delay_figure",
           "matched_fa_figure", "delay_by_magnitude_figure", "pairwise_figure",
           "detectability_figure", "detector_figures", "all_figures"]
