"""The Markdown report of an evaluation."""

from __future__ import annotations

import os

import numpy as np

from drinsgen.io.definitions import SENSOR_NAMES

from . import paper
from .metrics import class_delay_means, class_delay_sums, class_means


def percent(x):
    return "n/a" if x is None else f"{100 * x:.2f} %"


def interval(ci):
    return "" if not ci else f" [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def number(x, fmt="{:.1f}"):
    return "–" if x is None else fmt.format(x)


#: what an isolation figure of a detector that names no sensor reads
NOT_ISOLATING = "n/a (detection only)"


def _iso(m: dict, x, fmt=percent):
    """An isolation figure, or :data:`NOT_ISOLATING` for a detection-only detector."""
    return NOT_ISOLATING if not m.get("isolates", True) else fmt(x)


def follows_paper(m: dict) -> bool:
    """The dataset follows the paper's Table 2 design (decided from its stored config)."""
    return not m.get("paper_design_differences", ["unknown design"])


def headline(m: dict) -> list[str]:
    paper_ref = " (paper: 357/360 = 99.17 %)" if follows_paper(m) else ""
    correct = (f"correct diagnosis {m['n_correct']}/{m['n_fault_runs']} = {percent(m['correct_diagnosis_rate'])}"
               f"{interval(m['ci95']['correct_diagnosis_rate'])}{paper_ref}") if m.get("isolates", True) \
        else f"correct diagnosis {NOT_ISOLATING}"
    fa = m.get("detection_at_false_alarm_rate") or {}
    h = number((m.get("horizon_s") or 0) / 3600.0, "{:g}")
    at_fa = (f"detection within {h} h at {fa['target_per_hour']:g} false alarms/h (time-matched windows) "
             f"{percent(fa['detection_rate'])}{interval(fa['detection_rate_ci95'])}, "
             f"mean delay {number(fa['delay_s_mean'])} s, AUC {number(m['auc'], '{:.4f}')}"
             if fa.get("detection_rate") is not None else
             f"no time-matched windows: {fa.get('note') or 'no statistic per interval'}")
    return [
        f"{m['dataset']} ({m.get('detector')}): {m['n_runs']} runs ({m['n_fault_runs']} with a fault, "
        f"{m['n_fault_free_runs']} fault-free), {m['hours_fault_free']:.0f} pre-onset hours",
        correct,
        f"first alarm: detection within {h} h {percent(m['detection_rate'])}{interval(m['ci95']['detection_rate'])}, "
        f"isolation accuracy {_iso(m, m['isolation_accuracy'])}, "
        f"{m['n_false_alarms']} runs with a false alarm first "
        f"({number(m['false_alarms_per_hour'], '{:.2e}')} per hour on test)",
        f"delay: mean {number(m['delay_s']['mean'])} s, median {number(m['delay_s']['median'])} s, "
        f"p90 {number(m['delay_s']['p90'])} s; {m['n_undetected']} fault runs not detected within {h} h",
        at_fa,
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
        times = [number(means.get(c)) for c in (1, 2, 3)]
        corr = sum(r["correct"] for r in cells)
        runs = sum(r["runs"] for r in cells)
        p_t, (p_c, p_n) = paper.TABLE2[name]
        rows.append(f"| {name} | {' | '.join(times)} | {corr}/{runs} | "
                    f"{' / '.join(f'{x:.0f}' for x in p_t)} | {p_c}/{p_n} |")
    cm = class_means(m)
    for kind, label in (("gyro", "gyros"), ("acc", "accelerometers")):
        ours = [number(cm[kind].get(c)) for c in (1, 2, 3)]
        ref = paper.CLASS_MEANS[kind]
        rows.append(f"| **mean, {label}** | {' | '.join(ours)} | | "
                    f"{' / '.join(f'{x:.0f}' for x in ref)} | |")
    return rows


def _rate_ci(x, ci, isolates=True):
    return NOT_ISOLATING if not isolates else f"{percent(x)}{interval(ci)}"


def leaderboard_line(rows: list[dict]) -> str:
    """The leaderboard in one line: ``leaderboard: 1 a (detection at FA 97.5 %), 2 b (…)``."""
    def one(w):
        return (f"{number(w['detection_rank'], '{:d}')} {w['detector']} "
                f"(detection at FA {percent(w['detection_rate_at_fa'])})")
    return "leaderboard: " + ", ".join(one(w) for w in rows)


def _p(x) -> str:
    return "–" if x is None else f"{x:.3g}"


def pairwise_markdown(c: dict | None) -> list[str]:
    """The paired comparisons: per pair, the McNemar tests (Holm-adjusted p) and the
    bootstrap differences with their 95 % intervals."""
    if not c or not c.get("pairs"):
        return []
    sig = c["n_significant"]
    lines = ["", f"Paired comparisons on the same runs ({c['n_pairs']} pairs; exact McNemar tests, "
             f"{c['bootstrap_resamples']} paired bootstrap resamples of the positive windows; p: "
             f"Holm-adjusted over the pairs; significant at α = {c['alpha']:g}: "
             f"{sig.get('detection_at_fa', 0)} pairs in DR@FA, {sig.get('correct_diagnosis', 0)} in "
             "correct diagnosis):", "",
             "| A | B | DR@FA: A only / B only, p | correct diagnosis: A only / B only, p | "
             "Δ DR@FA [95 %], p | Δ AUC [95 %] | Δ delay at FA (s) [95 %] |", "|---" * 7 + "|"]

    def mc(t):
        return "–" if t is None else f"{t['a_only']} / {t['b_only']}, {_p(t.get('p_holm'))}"

    def bs(t, fmt="{:+.3f}", with_p=False):
        if not t or t.get("difference") is None:
            return "–"
        lo, hi = t["ci95"]
        p = f", {_p(t.get('p_holm'))}" if with_p else ""
        return f"{fmt.format(t['difference'])} [{fmt.format(lo)}, {fmt.format(hi)}]{p}"

    for row in c["pairs"]:
        lines.append(f"| `{row['a']}` | `{row['b']}` | {mc(row.get('detection_at_fa'))} | "
                     f"{mc(row.get('correct_diagnosis'))} | {bs(row.get('bootstrap_detection'), with_p=True)} | "
                     f"{bs(row.get('bootstrap_auc'))} | {bs(row.get('bootstrap_delay_s'), '{:+.0f}')} |")
    return lines


def _bin(b: dict) -> str:
    """``0.1–0.2 deg/h``; one value where the bin is a single magnitude."""
    span = f"{b['lo']:.4g}" if b["lo"] == b["hi"] else f"{b['lo']:.4g}–{b['hi']:.4g}"
    return f"{span} {b['unit']}"


def leaderboard_markdown(m: dict) -> list[str]:
    """The leaderboard section: one row per detector, the paired comparisons, then per fault
    kind and magnitude bin."""
    rows = m["leaderboard"]
    lines = ["", "## Leaderboard", ""] + leaderboard_table(m)
    lines += pairwise_markdown(m.get("comparisons"))
    return lines + _groups_markdown(m, rows)


def leaderboard_table(m: dict) -> list[str]:
    """How the leaderboard ranks, and its table (one row per detector)."""
    rows = m["leaderboard"]
    target = rows[0]["fa_target_per_hour"] if rows else None
    h = number((m.get("horizon_s") or 0) / 3600.0, "{:g}")
    lines = ["Every detector of this dataset (its `/detectors/<name>` groups, or the primary from "
             f"`/verdicts`) and every predictions file. **Detection rank** (the order of the table): by the "
             f"detection probability within H = {h} h at {number(target, '{:g}')} false alarms per hour "
             "(DR@FA), on time-matched windows (each fault run's H after its onset against the same span "
             "of runs fault-free there: a statistic of time alone scores its false-alarm share); a "
             "detector's rank is 1 + the number of detectors significantly better (exact McNemar on the "
             "same windows, Holm-corrected, α = 0.05), so detectors that do not differ share a rank. "
             "**Rank** (isolating detectors): the same by correct diagnosis (the paper's, first-alarm "
             "protocol: the first alarm after the onset names the faulty sensor, however late, as in the paper). First alarm: a run's first alarm decides it (before the onset: a false alarm, "
             f"never a detection; within {h} h after it: a detection). Restart: the test re-armed after "
             "each alarm, at the stored interval's resolution; ARL: pre-onset time not in alarm per "
             "false alarm. Brackets: 95 % Wilson intervals.", "",
             "| detection rank | rank | detector | DR@FA | delay at FA (s) | AUC | first alarm: detection "
             "| false alarms/h (≤ 95 % bound) | delay mean / median / p90 (s) | restart: detection | "
             "restart: ARL (h) | isolation accuracy | correct diagnosis |",
             "|---" * 13 + "|"]
    for w in rows:
        arl = w["restart_arl_h"]
        arl = "∞" if arl is None and w["restart_detection_rate"] is not None else number(arl, "{:.3g}")
        lines.append(
            f"| {number(w['detection_rank'], '{:d}')} | {number(w['rank'], '{:d}')} | `{w['detector']}` | "
            f"{_rate_ci(w['detection_rate_at_fa'], w['detection_rate_at_fa_ci95']) if w['detection_rate_at_fa'] is not None else '–'} | "
            f"{number(w['delay_s_at_fa'])} | {number(w['auc'], '{:.4f}')} | "
            f"{_rate_ci(w['detection_rate'], w['detection_rate_ci95'])} | "
            f"{number(w['false_alarms_per_hour'], '{:.2e}')} (≤ {number(w['false_alarms_per_hour_ub95'], '{:.2e}')}) | "
            f"{number(w['delay_s_mean'])} / {number(w['delay_s_median'])} / {number(w['delay_s_p90'])} | "
            f"{percent(w['restart_detection_rate'])} | {arl} | "
            f"{_rate_ci(w['isolation_accuracy'], w['isolation_accuracy_ci95'], w['isolates'])} | "
            f"{_rate_ci(w['correct_diagnosis_rate'], w['correct_diagnosis_rate_ci95'], w['isolates'])} |")
    return lines


def _groups_markdown(m: dict, rows: list[dict]) -> list[str]:
    """Per fault kind and magnitude bin, detectability, the operating characteristic."""
    detectors = m.get("detectors", {})
    lines = []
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
                         f"{number(g['delay_s']['mean'])} |")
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
                             f"{number(f['slope_per_decade'], '{:.2f}')} |")
    lines += ["", "Operating characteristic (figure `arl_delay.png`): at each level h of a detector's "
              "normalised statistic (h = 1: its own threshold), ARL to false alarm = Σ_runs "
              "min(τ_pre(h), pre-onset exposure) / #(runs with τ_pre(h)) (∞ when none alarms), against "
              "the mean of τ_post(h) − onset over the fault runs with no earlier passage and one within H "
              "(first-alarm protocol); `metrics.json` holds the curves "
              "(`detectors.<name>.operating_characteristic`). Detectors without an operating curve "
              "(a predictions file without `score`) have no rows here and are named on the figure.", ""]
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
                         f"{'∞' if arl is None and oc['exposure_h'] else number(arl, '{:.3g}')} | "
                         f"{number(oc['mean_delay_s'][g])} | {percent(oc['detection_fraction'][g])} |")
    return lines


#: the levels (× a detector's own threshold) at which the report tabulates its operating characteristic
OC_LEVELS = (1.0, 2.0, 5.0, 10.0)


#: the leaderboard's figures that are left out when they would be empty, and why
SKIPPED_FIGURES = {"detection_at_fa.png": "no detector has a statistic per stored interval",
                   "arl_delay.png": "no detector has an operating curve with a finite point",
                   "pairwise.png": "one detector: no pair to compare"}


def write_report(m: dict, figures: list[str], folder: str, comparison: list[dict] | None = None) -> str:
    lines = [f"# Evaluation of `{m['dataset']}`", ""]
    lines += [f"- {h}" for h in headline(m)]
    lines += ["", f"Shards: {len(m['paths'])}; config hash `{m['config_hash']}`."]
    if m.get("leaderboard"):
        lines += leaderboard_markdown(m)
        lines += ["", f"The sections below score the dataset's primary detector, `{m.get('detector')}` "
                  "(`/verdicts`, `/scores`)."]
    h = number((m.get("horizon_s") or 0) / 3600.0, "{:g}")
    lines += ["", "## Detection", "",
              f"First-alarm protocol (the paper's): each run's first alarm decides it; before the onset "
              f"it is a false alarm and the run is never detected, within H = {h} h after it a detection.", "",
              "| metric | value | 95 % CI (Wilson) or bound |", "|---|---|---|",
              f"| detection rate (within H) | {percent(m['detection_rate'])} | {interval(m['ci95']['detection_rate'])} |",
              f"| missed (no first alarm within H; {m.get('n_late', 0)} later) | {percent(m['missed_detection_rate'])} | |",
              f"| correct diagnosis rate | {_iso(m, m['correct_diagnosis_rate'])} | {interval(m['ci95']['correct_diagnosis_rate'])} |",
              f"| isolation accuracy (detected runs) | {_iso(m, m['isolation_accuracy'])} | {interval(m['ci95']['isolation_accuracy'])} |",
              f"| runs whose first alarm is false | {m['runs_with_false_alarm']} / {m['n_runs']} "
              f"({m.get('n_fault_runs_with_false_alarm', 0)} fault runs) | {interval(m['ci95']['false_alarm_run_rate'])} |",
              f"| false alarms per hour on test | {number(m['false_alarms_per_hour'], '{:.2e}')} "
              f"({m['n_false_alarms']} in {m.get('hours_on_test', 0):.1f} h before the first alarms) | "
              f"≤ {number(m.get('false_alarms_per_hour_ub95'), '{:.2e}')} (one-sided, Poisson) |"]
    rs = m.get("restart")
    if rs:
        arl = "∞" if rs["arl_false_alarm_h"] is None else number(rs["arl_false_alarm_h"], "{:.3g}")
        lines += [f"| restart: detection rate (an alarm raised within H) | {percent(rs['detection_rate'])} | "
                  f"{interval(rs['detection_rate_ci95'])} |",
                  f"| restart: false alarms per hour not in alarm | {number(rs['false_alarms_per_hour'], '{:.2e}')} "
                  f"({rs['n_false_alarms']} in {rs['quiet_hours']:.1f} h; ARL {arl} h) | "
                  f"≤ {number(rs['false_alarms_per_hour_ub95'], '{:.2e}')} |",
                  f"| restart: fault runs with the alarm on at the onset | {rs['alarm_at_onset']} | |"]
    fa = m.get("detection_at_false_alarm_rate") or {}
    if fa.get("detection_rate") is not None:
        lines += [f"| detection within H at {fa['target_per_hour']:g} false alarms/h (time-matched windows) | "
                  f"{percent(fa['detection_rate'])} (level {fa['level']:.3g}, window false-alarm share "
                  f"{fa['false_share']:.3g} ≤ p* = {fa['target_share']:.3g}) | {interval(fa['detection_rate_ci95'])} |"]
    lines += [f"| ROC AUC on time-matched windows (all / gyro / accelerometer) | "
              f"{number(m['roc']['overall']['auc'], '{:.4f}')} / "
              f"{number(m['roc']['gyro']['auc'], '{:.4f}')} / {number(m['roc']['acc']['auc'], '{:.4f}')} | |",
              f"| partial AUC, FPR ≤ 0.1 (McClish) | {number(m['roc']['overall'].get('partial_auc_fpr_0_1'), '{:.4f}')} | |",
              "",
              "A false-alarm rate is bounded, not just counted: with k false alarms in T hours the "
              "one-sided 95 % Poisson upper bound is χ²₀.₉₅(2k+2)/(2T), 3.0/T when k = 0.",
              "", "## Detection delay", "",
              "Delay = the first alarm's time − the labelled onset, over the fault runs detected within "
              "H (first-alarm protocol). Excluded: fault-free runs, fault runs whose first alarm came "
              "before the onset (false alarms) and fault runs with no first alarm within H (missed).", "",
              f"Mean {number(m['delay_s']['mean'])} s, median {number(m['delay_s']['median'])} s, "
              f"90th percentile {number(m['delay_s']['p90'])} s over {m['delay_s']['n']} detected runs; "
              f"{m['n_undetected']} fault runs were not detected and are not in these figures.", "",
              "| sensor | runs | detected | correct | mean delay (s) |", "|---|---|---|---|---|"]
    for name, row in m["per_sensor"].items():
        correct = row["correct"] if row["correct"] is not None else NOT_ISOLATING
        lines.append(f"| {name} | {row['runs']} | {row['detected']} | {correct} | {number(row['delay_s_mean'])} |")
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
            lines.append(f"| {c['label']} | {c['n_runs']} | {percent(c['correct_diagnosis_rate'])} | "
                         f"{percent(c['detection_rate'])} | {number(c['false_alarms_per_hour'], '{:.2e}')} | "
                         f"{number(c['auc'], '{:.4f}')} | {number(c['delay_s']['mean'])} |")
    lines += ["", "## Figures", ""]
    for p in figures:
        rel = os.path.relpath(p, folder)
        lines.append(f"![{os.path.basename(p)}]({rel})")
    written = {os.path.basename(p) for p in figures}
    if "roc_detectors.png" in written:  # the leaderboard's figures were asked for
        skipped = [f"`{name}` ({why})" for name, why in SKIPPED_FIGURES.items() if name not in written]
        if skipped:
            lines += ["", "Not drawn, having nothing to show: " + "; ".join(skipped) + "."]
    path = os.path.join(folder, "report.md")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    return path


__all__ = ["percent", "interval", "number", "NOT_ISOLATING", "follows_paper", "headline",
           "table2_markdown", "leaderboard_line", "pairwise_markdown", "leaderboard_markdown",
           "leaderboard_table", "OC_LEVELS", "SKIPPED_FIGURES", "write_report"]
