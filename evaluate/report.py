"""The Markdown report of an evaluation."""

from __future__ import annotations

import os

import numpy as np

from drinsgen.io.definitions import SENSOR_NAMES

from . import paper
from .metrics import class_delay_means, class_delay_sums, class_means


def _pct(x):
    return "n/a" if x is None else f"{100 * x:.2f} %"


def _ci(ci):
    return "" if not ci else f" [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def _num(x, fmt="{:.1f}"):
    return "–" if x is None else fmt.format(x)


#: what an isolation figure of a detector that names no sensor reads
NOT_ISOLATING = "n/a (detection only)"


def _iso(m: dict, x, fmt=_pct):
    """An isolation figure, or :data:`NOT_ISOLATING` for a detection-only detector."""
    return NOT_ISOLATING if not m.get("isolates", True) else fmt(x)


def follows_paper(m: dict) -> bool:
    """The dataset follows the paper's Table 2 design (decided from its stored config)."""
    return not m.get("paper_design_differences", ["unknown design"])


def headline(m: dict) -> list[str]:
    paper_ref = " (paper: 357/360 = 99.17 %)" if follows_paper(m) else ""
    correct = (f"correct diagnosis {m['n_correct']}/{m['n_fault_runs']} = {_pct(m['correct_diagnosis_rate'])}"
               f"{_ci(m['ci95']['correct_diagnosis_rate'])}{paper_ref}") if m.get("isolates", True) \
        else f"correct diagnosis {NOT_ISOLATING}"
    return [
        f"{m['dataset']}: {m['n_runs']} runs ({m['n_fault_runs']} with a fault, "
        f"{m['n_fault_free_runs']} fault-free), {m['hours_fault_free']:.0f} fault-free hours",
        correct,
        f"detection rate {_pct(m['detection_rate'])}{_ci(m['ci95']['detection_rate'])}, "
        f"isolation accuracy {_iso(m, m['isolation_accuracy'])}, "
        f"false alarms {m['n_false_alarms']} ({_num(m['false_alarms_per_hour'], '{:.2e}')} per hour), "
        f"AUC {_num(m['auc'], '{:.4f}')}",
        f"delay: mean {_num(m['delay_s']['mean'])} s, median {_num(m['delay_s']['median'])} s, "
        f"p90 {_num(m['delay_s']['p90'])} s; {m['n_undetected']} fault runs never detected",
    ]


def table2_markdown(m: dict) -> list[str]:
    rows = ["| sensor | class 1 (s) | class 2 (s) | class 3 (s) | correct/runs | paper (s) | paper correct |",
            "|---|---|---|---|---|---|---|"]
    for name in SENSOR_NAMES:
        if name not in m["table2"]:
            continue
        cells = list(m["table2"][name].values())
        # a class's mean over its correct runs, whatever the magnitudes in it (both signs
        # of a class are two magnitudes when the faults' sign is random)
        means = class_delay_means(class_delay_sums(cells))
        times = [_num(means.get(c)) for c in (1, 2, 3)]
        corr = sum(r["correct"] for r in cells)
        runs = sum(r["runs"] for r in cells)
        p_t, (p_c, p_n) = paper.TABLE2[name]
        rows.append(f"| {name} | {' | '.join(times)} | {corr}/{runs} | "
                    f"{' / '.join(f'{x:.0f}' for x in p_t)} | {p_c}/{p_n} |")
    cm = class_means(m)
    for kind, label in (("gyro", "gyros"), ("acc", "accelerometers")):
        ours = [_num(cm[kind].get(c)) for c in (1, 2, 3)]
        ref = paper.CLASS_MEANS[kind]
        rows.append(f"| **mean, {label}** | {' | '.join(ours)} | | "
                    f"{' / '.join(f'{x:.0f}' for x in ref)} | |")
    return rows


def _rate_ci(x, ci, isolates=True):
    return NOT_ISOLATING if not isolates else f"{_pct(x)}{_ci(ci)}"


def leaderboard_line(rows: list[dict]) -> str:
    """The leaderboard in one line: ``leaderboard: 1 a (correct 97.50 %), – b (AUC 0.9312)``."""
    def one(w):
        key = (f"correct {_pct(w['correct_diagnosis_rate'])}" if w["isolates"]
               else f"AUC {_num(w['auc'], '{:.4f}')}, detection only")
        return f"{_num(w['rank'], '{:d}')} {w['detector']} ({key})"
    return "leaderboard: " + ", ".join(one(w) for w in rows)


def _bin(b: dict) -> str:
    """``0.1–0.2 deg/h``; one value where the bin is a single magnitude."""
    span = f"{b['lo']:.4g}" if b["lo"] == b["hi"] else f"{b['lo']:.4g}–{b['hi']:.4g}"
    return f"{span} {b['unit']}"


def leaderboard_markdown(m: dict) -> list[str]:
    """The leaderboard section: one row per detector, then per fault kind and magnitude bin."""
    rows = m["leaderboard"]
    target = rows[0]["fa_target_per_hour"] if rows else None
    lines = ["", "## Leaderboard", "",
             "Every detector of this dataset (its `/detectors/<name>` groups, or the primary from "
             "`/verdicts`) and every predictions file. Rank: isolating detectors by correct-diagnosis "
             "rate, then ROC AUC, then detection rate; detection-only detectors (no rank) follow by "
             "detection rank, which orders every detector by ROC AUC, then detection rate at "
             f"{_num(target, '{:g}')} false alarms per fault-free hour (DR@FA, read from the operating "
             "curve; – without one), then detection rate; both then by the shorter mean delay, and "
             "detectors equal in every key share a rank. pAUC: partial AUC up to that FPR, "
             "standardised (McClish; 0.5 chance, 1 perfect). Brackets: 95 % Wilson intervals.", "",
             "| rank | detection rank | detector | AUC | pAUC ≤ 0.01 | pAUC ≤ 0.1 | DR@FA | detection rate "
             "| false alarms/h (≤ 95 % bound) | delay mean / median / p90 (s) | isolation accuracy "
             "| correct diagnosis |",
             "|---" * 12 + "|"]
    for w in rows:
        lines.append(
            f"| {_num(w['rank'], '{:d}')} | {w['detection_rank']} | `{w['detector']}` | {_num(w['auc'], '{:.4f}')} | "
            f"{_num(w['partial_auc_fpr_0_01'], '{:.4f}')} | {_num(w['partial_auc_fpr_0_1'], '{:.4f}')} | "
            f"{_rate_ci(w['detection_rate_at_fa'], w['detection_rate_at_fa_ci95']) if w['detection_rate_at_fa'] is not None else '–'} | "
            f"{_rate_ci(w['detection_rate'], w['detection_rate_ci95'])} | "
            f"{_num(w['false_alarms_per_hour'], '{:.2e}')} (≤ {_num(w['false_alarms_per_hour_ub95'], '{:.2e}')}) | "
            f"{_num(w['delay_s_mean'])} / {_num(w['delay_s_median'])} / {_num(w['delay_s_p90'])} | "
            f"{_rate_ci(w['isolation_accuracy'], w['isolation_accuracy_ci95'], w['isolates'])} | "
            f"{_rate_ci(w['correct_diagnosis_rate'], w['correct_diagnosis_rate_ci95'], w['isolates'])} |")
    detectors = m.get("detectors", {})
    lines += ["", "Per fault kind and |magnitude| bin (log-spaced per sensor type):", "",
              "| detector | group | runs | detection rate | correct diagnosis | mean delay (s) |",
              "|---|---|---|---|---|---|"]
    for w in rows:
        d = detectors.get(w["detector"], {})
        groups = [(f"kind {k}", g) for k, g in d.get("per_fault_kind", {}).items()]
        for kind, bins in d.get("per_magnitude_bin", {}).items():
            groups += [(f"{kind} {_bin(b)}", b) for b in bins]
        for label, g in groups:
            lines.append(f"| `{w['detector']}` | {label} | {g['runs']} | "
                         f"{_rate_ci(g['detection_rate'], g['detection_rate_ci95'])} | "
                         f"{_rate_ci(g['correct_diagnosis_rate'], g['correct_diagnosis_rate_ci95'], w['isolates'])} | "
                         f"{_num(g['delay_s']['mean'])} |")
    lines += ["", "Detectability (figure `detectability.png`): P(correct diagnosis) against |magnitude| "
              "(P(detected) for a detection-only detector), a logistic fit on log10|magnitude| over the "
              "fault runs of the bias kinds, per sensor type (all kinds, then each kind with enough runs); "
              "m50: the magnitude at 50 %.", "",
              "| detector | sensors | kind | runs | succeeded | sampled range | m50 | slope per decade |",
              "|---|---|---|---|---|---|---|---|"]
    for w in rows:
        for stype, fits in detectors.get(w["detector"], {}).get("detectability", {}).items():
            for f in fits:
                m50 = f"{f['magnitude_50']:.3g} {f['unit']}" if f["magnitude_50"] is not None else f"– ({f['note']})"
                lines.append(f"| `{w['detector']}` | {stype} | {f['kind']} | {f['runs']} | {f['success']} | "
                             f"{f['range'][0]:.3g}–{f['range'][1]:.3g} {f['unit']} | {m50} | "
                             f"{_num(f['slope_per_decade'], '{:.2f}')} |")
    lines += ["", "Operating characteristic (figure `arl_delay.png`): at each level h of a detector's "
              "normalised statistic (h = 1: its own threshold), ARL to false alarm = Σ_runs "
              "min(τ_pre(h), pre-onset exposure) / #(runs with τ_pre(h)) (∞ when none alarms), against "
              "the mean of τ_post(h) − onset over the detected fault runs; `metrics.json` holds the "
              "curves (`detectors.<name>.operating_characteristic`). Detectors without an operating "
              "curve (the verdicts of `/verdicts`, a predictions file without `score`) are not shown.", ""]
    curves = [(w["detector"], detectors.get(w["detector"], {}).get("operating_characteristic")) for w in rows]
    curves = [(name, oc) for name, oc in curves if oc]
    if curves:
        lines += ["| detector | level h | ARL to false alarm (h) | mean delay (s) | detection fraction |",
                  "|---|---|---|---|---|"]
    for name, oc in curves:
        levels = np.asarray(oc["levels"])
        for g in sorted({int(np.argmin(np.abs(np.log(levels / h)))) for h in OC_LEVELS}):
            arl = oc["arl_false_alarm_h"][g]
            lines.append(f"| `{name}` | {levels[g]:.3g} | "
                         f"{'∞' if arl is None and oc['exposure_h'] else _num(arl, '{:.3g}')} | "
                         f"{_num(oc['mean_delay_s'][g])} | {_pct(oc['detection_fraction'][g])} |")
    return lines


#: the levels (× a detector's own threshold) at which the report tabulates its operating characteristic
OC_LEVELS = (1.0, 2.0, 5.0, 10.0)


def write_report(m: dict, figures: list[str], folder: str, comparison: list[dict] | None = None) -> str:
    lines = [f"# Evaluation of `{m['dataset']}`", ""]
    lines += [f"- {h}" for h in headline(m)]
    lines += ["", f"Shards: {len(m['paths'])}; config hash `{m['config_hash']}`."]
    if m.get("leaderboard"):
        lines += leaderboard_markdown(m)
        lines += ["", f"The sections below score the dataset's primary detector, `{m.get('detector')}` "
                  "(`/verdicts`, `/scores`)."]
    lines += ["", "## Detection", "",
              "| metric | value | 95 % CI (Wilson) or bound |", "|---|---|---|",
              f"| detection rate | {_pct(m['detection_rate'])} | {_ci(m['ci95']['detection_rate'])} |",
              f"| missed detection rate | {_pct(m['missed_detection_rate'])} | |",
              f"| correct diagnosis rate | {_iso(m, m['correct_diagnosis_rate'])} | {_ci(m['ci95']['correct_diagnosis_rate'])} |",
              f"| isolation accuracy (detected runs) | {_iso(m, m['isolation_accuracy'])} | {_ci(m['ci95']['isolation_accuracy'])} |",
              f"| runs with a false alarm | {m['runs_with_false_alarm']} / {m['n_runs']} | {_ci(m['ci95']['false_alarm_run_rate'])} |",
              f"| false alarms per hour | {_num(m['false_alarms_per_hour'], '{:.2e}')} "
              f"({m['n_false_alarms']} in {m['hours_fault_free']:.1f} fault-free h) | "
              f"≤ {_num(m.get('false_alarms_per_hour_ub95'), '{:.2e}')} (one-sided, Poisson) |",
              f"| ROC AUC (all / gyro / accelerometer) | {_num(m['roc']['overall']['auc'], '{:.4f}')} / "
              f"{_num(m['roc']['gyro']['auc'], '{:.4f}')} / {_num(m['roc']['acc']['auc'], '{:.4f}')} | |",
              f"| partial AUC, FPR ≤ 0.1 (McClish) | {_num(m['roc']['overall'].get('partial_auc_fpr_0_1'), '{:.4f}')} | |",
              "",
              "The false-alarm rate is bounded, not just counted: with k alarms in T fault-free "
              "hours the one-sided 95 % Poisson upper bound is χ²₀.₉₅(2k+2)/(2T), 3.0/T when k = 0, "
              "so a dataset with no false alarm shows only that the rate is below that bound "
              "(the false-alarm budget figure plots this bound against the threshold).",
              "", "## Detection delay", "",
              "Delay = declared time of the first confirmed alarm at or after the onset − the "
              "labelled onset, over the detected fault runs. Excluded: fault-free runs, and fault "
              "runs with no confirmed alarm after the onset (missed). A run with a false alarm "
              "before the onset is kept, with its first post-onset alarm "
              f"({m.get('n_detected_after_false_alarm', 0)} such runs here).", "",
              f"Mean {_num(m['delay_s']['mean'])} s, median {_num(m['delay_s']['median'])} s, "
              f"90th percentile {_num(m['delay_s']['p90'])} s over {m['delay_s']['n']} detected runs; "
              f"{m['n_undetected']} fault runs were never detected and are not in these figures.", "",
              "| sensor | runs | detected | correct | mean delay (s) |", "|---|---|---|---|---|"]
    for name, row in m["per_sensor"].items():
        correct = row["correct"] if row["correct"] is not None else NOT_ISOLATING
        lines.append(f"| {name} | {row['runs']} | {row['detected']} | {correct} | {_num(row['delay_s_mean'])} |")
    if m["table2"] and follows_paper(m):
        lines += ["", "## The paper's Table 2", "",
                  "Mean diagnosis time of the correct diagnoses per magnitude class, ours beside the "
                  "paper's (gyro 0.1/0.2/0.3 °/h, accelerometer 1000/2000/3000 µg). Here the "
                  "diagnosis time is the first confirmed alarm's time − onset over the correct "
                  "diagnoses only (first alarm after the onset, on the faulty sensor): missed runs, "
                  "runs blamed on another sensor and runs with a false alarm before the onset are "
                  "excluded, and counted in correct/runs.", ""]
        lines += table2_markdown(m)
    elif m["table2"]:
        lines += ["", "No comparison with the paper's Table 2: this dataset does not follow its "
                  "design (" + "; ".join(m.get("paper_design_differences", ["design unknown"])) +
                  "). Generate with `experiment=paper_table2` for that comparison."]
    columns = m["system_confusion"].get("column_labels", m["system_confusion"]["labels"])
    lines += ["", "## Isolation", "", "Which system was blamed (rows: truth, columns: first alarm; "
              "an alarm that names no sensor blames no system):", "",
              "| | " + " | ".join(columns) + " |",
              "|---" * (len(columns) + 1) + "|"]
    for lab, row in zip(m["system_confusion"]["labels"], m["system_confusion"]["matrix"]):
        lines.append(f"| {lab} | " + " | ".join(str(v) for v in row) + " |")
    if comparison:
        lines += ["", "## Comparison across datasets", "",
                  "| dataset | runs | correct | detection | false alarms/h | AUC | mean delay (s) |",
                  "|---|---|---|---|---|---|---|"]
        for c in comparison:
            lines.append(f"| {c['label']} | {c['n_runs']} | {_pct(c['correct_diagnosis_rate'])} | "
                         f"{_pct(c['detection_rate'])} | {_num(c['false_alarms_per_hour'], '{:.2e}')} | "
                         f"{_num(c['auc'], '{:.4f}')} | {_num(c['delay_s']['mean'])} |")
    lines += ["", "## Figures", ""]
    for p in figures:
        rel = os.path.relpath(p, folder)
        lines.append(f"![{os.path.basename(p)}]({rel})")
    path = os.path.join(folder, "report.md")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    return path
