"""``python -m drinsgen.evaluate.cards``: every figure of the dataset cards, written from the
datasets themselves.

A card (``datasets/cards/*.md``) is prose, written by hand, that says what a dataset is and
how it is made, and blocks of figures that only this command writes::

    <!-- card: leaderboard realistic-test-full -->
    … (replaced on every run) …
    <!-- /card -->

The first word after ``card:`` is the block's kind, the second the dataset's folder under
the datasets root (``--datasets``, default ``datasets``; a generation's ``output_dir``).
Each block starts with the line that says where its figures come from: the date, the
dataset, the drinsgen and data versions of its shards, its config hash (and, for a benchmark
split, whether it is its manifest's).  The kinds:

``summary``
    the dataset's primary detector: runs, correct diagnosis, detections and false alarms
    (first-alarm protocol), delays, detection at the matched false-alarm rate;
``leaderboard``
    every detector stored with the dataset and every predictions file in the dataset's
    ``predictions/`` folder (``drinsgen-detect … output=DATASET/predictions/NAME.h5``,
    matched to it by config hash): the leaderboard, the number of pairs that differ
    significantly, the paired comparisons, and the smallest difference in detection the
    split resolves;
``table2``
    the paper's Table 2 beside ours (diagnosis times per sensor and magnitude class);
``runs``
    one row per run (fault, onset, first alarm, the sensor it names, delay);
``generation``
    per shard: runs, generation time, file size;
``observability``
    the observability degree's crossing times and final values (``observability.csv`` of
    ``drinsgen experiment=observability``);
``manifests``
    the shipped manifests of a benchmark tier (the second word: the tier's name), read from
    ``datasets/manifests/`` (no dataset needed).

``--kinds generation,manifests`` writes only the blocks of those kinds and leaves the others
as they are (the generation times of a split generated again, without scoring it).

Exit status 0 when every block was written, 1 when a dataset is missing (``--skip-missing``
leaves such blocks as they are), 2 for bad input.
"""

from __future__ import annotations

import argparse
import csv
import datetime as _dt
import glob
import json
import os
import re
import sys

import numpy as np

from drinsgen import DATA_VERSION, DATA_VERSION_SINCE, __version__
from drinsgen.cli import comma_choices
from drinsgen.io.data import DatasetError, open_dataset
from drinsgen.io.definitions import SENSOR_NAMES

from .app import score_dataset
from .protocol import DEFAULT_FALSE_ALARMS_PER_HOUR, DEFAULT_HORIZON_S
from .report import headline, interval, leaderboard_table, number, pairwise_markdown, percent, table2_markdown
from .stats import ALPHA, power_binomial_difference

#: a block: its opening comment (kind, dataset, options), its body, its closing comment
BLOCK = re.compile(r"(?P<open><!-- card: (?P<spec>[^>]*?) -->\n)(?P<body>.*?)(?P<close><!-- /card -->)", re.S)
KINDS = ("summary", "leaderboard", "table2", "runs", "generation", "observability", "manifests")


class CardError(ValueError):
    """A card that cannot be written: the message names the card, the block and the field."""


def provenance(ds, name: str) -> str:
    """The block's first line: where its figures come from."""
    versions = sorted({str(v) for v in _shard_attr(ds, "drinsgen_version")})
    current = all(_release(DATA_VERSION_SINCE) <= _release(v) <= _release(__version__) for v in versions)
    data = f"data version {DATA_VERSION}" if current else "data version of drinsgen " + ", ".join(versions)
    bench = ds.config.get("benchmark") or {}
    manifest = ""
    if bench.get("name"):
        from drinsgen.io.manifest import find_manifest
        try:
            with open(find_manifest(bench)) as f:
                want = json.load(f)["config_hash"]
            same = want == str(ds.attrs["config_hash"])
            manifest = f"; {'its' if same else 'not its'} manifest's config"
        except (FileNotFoundError, KeyError):
            manifest = "; no manifest"
    return (f"*Written by `python -m drinsgen.evaluate.cards` on {_dt.date.today().isoformat()} from "
            f"`{name}`: {len(ds.shards)} shard(s), {sum(s['n'] for s in ds.shards)} runs, "
            f"drinsgen {', '.join(versions)}, {data}, config hash `{ds.attrs['config_hash']}`{manifest}.*")


def _release(version: str) -> tuple:
    """``"0.10.0"`` as (0, 10, 0), for ordering releases (an unreadable one sorts first)."""
    try:
        return tuple(int(p) for p in str(version).split("."))
    except ValueError:
        return (-1,)


def _shard_attr(ds, key):
    import h5py
    out = []
    for s in ds.shards:
        with h5py.File(s["path"], "r") as f:
            out.append(f.attrs.get(key))
    return out


def _summary(m: dict) -> list[str]:
    # without a fault run, only the runs and the false alarms say anything
    lines = [f"- {line}" for line in (headline(m) if m["n_fault_runs"] else headline(m)[:1])]
    rs = m.get("restart")
    if rs:
        det = (f"detection within {m['horizon_s'] / 3600:g} h {percent(rs['detection_rate'])}"
               f"{interval(rs['detection_rate_ci95'])}, ") if m["n_fault_runs"] else ""
        lines.append(f"- restart: {det}{rs['n_false_alarms']} false alarms in "
                     f"{rs['quiet_hours']:.0f} quiet pre-onset hours (≤ {number(rs['false_alarms_per_hour_ub95'], '{:.2e}')}"
                     f" per hour, 95 % bound)")
    lines.append(f"- first alarm: {m['n_false_alarms']} runs with a false alarm first in {m['hours_on_test']:.0f} "
                 f"hours on test (≤ {number(m['false_alarms_per_hour_ub95'], '{:.2e}')} per hour, 95 % bound)")
    return lines


def _leaderboard(m: dict) -> list[str]:
    c = m["comparisons"]
    sig = c["n_significant"]
    fa = m.get("detection_at_false_alarm_rate") or {}
    P = fa.get("n_positive") or 0
    lines = leaderboard_table(m)
    lines += ["", f"**Pairs that differ significantly** (exact McNemar, Holm-adjusted, α = {ALPHA:g}; "
              f"{c['n_pairs']} pairs): {sig.get('detection_at_fa', 0)} in detection at the matched rate, "
              f"{sig.get('correct_diagnosis', 0)} in correct diagnosis."]
    if P:
        lines.append(f"With {P} positive windows, a difference in detection of "
                     f"{100 * power_binomial_difference(P, 0.5):.0f} points near 50 % "
                     f"({100 * power_binomial_difference(P, 0.1):.0f} near 10 %) is found with 80 % power "
                     "(two-sided, independent outcomes; paired detectors resolve less).")
        lines += _power_by_size(P / max(m["n_runs"], 1))
    return lines + pairwise_markdown(c)


def split_sizes() -> dict[str, int]:
    """The runs of a benchmark split of each size, from ``conf/size/*.yaml``
    (``n_trajectories`` per shard × ``benchmark.shards``, one shard where it gives none)."""
    import yaml

    import drinsgen.conf
    out = {}
    for path in sorted(glob.glob(os.path.join(os.path.dirname(drinsgen.conf.__file__), "size", "*.yaml"))):
        with open(path) as f:
            cfg = yaml.safe_load(f)
        bench = cfg.get("benchmark") or {}
        out[bench.get("size", os.path.basename(path)[:-5])] = int(cfg["n_trajectories"]) * int(bench.get("shards", 1))
    return dict(sorted(out.items(), key=lambda kv: kv[1]))


def _power_by_size(fault_share: float) -> list[str]:
    """What each split size resolves: the smallest difference in a rate over the fault runs
    (detection at the matched false-alarm rate, correct diagnosis) found with 80 % power."""
    lines = ["", f"**What each size resolves** (80 % power, α = {ALPHA:g}, two-sided; the fault runs "
             f"at this split's share, {100 * fault_share:.0f} %; the same for detection at the matched "
             "rate and for correct diagnosis, both rates over the fault runs):", "",
             "| size | runs | fault runs | near 50 % | near 10 % |", "|---|---:|---:|---:|---:|"]
    for size, runs in split_sizes().items():
        P = int(round(fault_share * runs))
        lines.append(f"| {size} | {runs} | {P} | {100 * power_binomial_difference(P, 0.5):.1f} points | "
                     f"{100 * power_binomial_difference(P, 0.1):.1f} points |")
    return lines


def _table2(m: dict) -> list[str]:
    return [f"Correct diagnoses {m['n_correct']}/{m['n_fault_runs']} = {percent(m['correct_diagnosis_rate'])}"
            f"{interval(m['ci95']['correct_diagnosis_rate'])}; {m['n_false_alarms']} runs with a false alarm "
            f"before the onset; mean diagnosis time {number(m['delay_s']['mean'])} s (median "
            f"{number(m['delay_s']['median'])} s, p90 {number(m['delay_s']['p90'])} s).", ""] + table2_markdown(m)


def _runs(ds, m: dict) -> list[str]:
    from .metrics import run_table
    r = run_table(ds, horizon_s=m["horizon_s"])
    lines = ["| run | fault | magnitude | onset (h) | first alarm (h) | names | delay (s) |",
             "|---|---|---|---|---|---|---|"]
    for b in range(len(r.fault_sensor)):
        s = int(r.fault_sensor[b])
        fault = SENSOR_NAMES[s] if s >= 0 else "none"
        unit = "°/h" if 0 <= s < 6 else "µg"
        mag = f"{r.fault_magnitude[b]:g} {unit}" if s >= 0 else "–"
        onset = f"{r.fault_time_s[b] / 3600:.3f}" if s >= 0 else "–"
        t = r.time_s[b]
        names = SENSOR_NAMES[int(r.sensor[b])] if r.alarm[b] and r.sensor[b] >= 0 else "–"
        delay = f"{r.delay_s[b]:.0f}" if r.detected[b] else "–"
        lines.append(f"| {b} | {fault} | {mag} | {onset} | {number(t / 3600 if np.isfinite(t) else None, '{:.3f}')} "
                     f"| {names} | {delay} |")
    return lines


def _generation(ds) -> list[str]:
    secs = _shard_attr(ds, "generation_seconds")
    lines = ["| shard | runs | generation (s) | size (MB) |", "|---|---|---|---|"]
    for s, t in zip(ds.shards, secs):
        lines.append(f"| {os.path.basename(s['path'])} | {s['n']} | {number(None if t is None else float(t))} | "
                     f"{os.path.getsize(s['path']) / 1e6:.0f} |")
    total = sum(float(t) for t in secs if t is not None)
    lines.append(f"| all | {sum(s['n'] for s in ds.shards)} | {total:.1f} | "
                 f"{sum(os.path.getsize(s['path']) for s in ds.shards) / 1e6:.0f} |")
    return lines


def _observability(folder: str) -> list[str]:
    path = os.path.join(folder, "observability.csv")
    if not os.path.exists(path):
        raise FileNotFoundError(path)
    with open(path) as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(r["time_s"]) for r in rows]) / 3600.0
    cols = [c for c in rows[0] if c != "time_s"]
    lines = [f"*Written by `python -m drinsgen.evaluate.cards` on {_dt.date.today().isoformat()} from "
             f"`{os.path.basename(folder)}/observability.csv` (drinsgen {__version__}).*", "",
             "| observation set, bias | first time η > 10 (h) | η after the last step |", "|---|---|---|"]
    for c in cols:
        eta = np.array([float(r[c]) for r in rows])
        above = np.flatnonzero(eta > 10.0)
        lines.append(f"| {c.replace('_', ', ', 1)} | {number(t[above[0]] if len(above) else None, '{:.2f}')} | {eta[-1]:.3g} |")
    return lines


def _manifests(tier: str) -> list[str]:
    from drinsgen.io.manifest import REPO_MANIFESTS
    paths = sorted(glob.glob(os.path.join(REPO_MANIFESTS, f"{tier}-v*-*-*.json")))
    if not paths:
        raise FileNotFoundError(f"no manifest of tier {tier!r} in {REPO_MANIFESTS}")
    lines = [f"*Written by `python -m drinsgen.evaluate.cards` on {_dt.date.today().isoformat()} from the "
             f"manifests of `{tier}` (drinsgen {__version__}, data version {DATA_VERSION}).*", "",
             "| manifest | runs | drinsgen | data version | config hash | content digest | size (MB) |",
             "|---|---|---|---|---|---|---|"]
    for p in paths:
        with open(p) as f:
            man = json.load(f)
        size = sum(s.get("bytes", 0) for s in man["shards"].values()) / 1e6
        lines.append(f"| `{os.path.basename(p)[:-5]}` | {man['n_runs']} | {man['drinsgen_version']} | "
                     f"{man['data_version']} | `{man['config_hash']}` | `{man['content_digest'][:16]}` | "
                     f"{size:.0f} |")
    return lines


def write_block(kind: str, folder: str, name: str, cache: dict, horizon_s: float, fa: float) -> list[str]:
    """The lines of one block."""
    if kind == "observability":
        return _observability(folder)
    if kind == "manifests":
        return _manifests(name)
    if folder not in cache:
        cache[folder] = [open_dataset(folder), None]
    ds = cache[folder][0]
    if kind == "generation":  # the shards' own attributes: nothing to score
        return [provenance(ds, name), ""] + _generation(ds)
    if cache[folder][1] is None:
        predictions = sorted(glob.glob(os.path.join(folder, "predictions", "*.h5")))
        cache[folder][1] = score_dataset(ds, predictions, fa, horizon_s)
    m = cache[folder][1]
    body = {"summary": lambda: _summary(m), "leaderboard": lambda: _leaderboard(m), "table2": lambda: _table2(m),
            "runs": lambda: _runs(ds, m)}[kind]()
    return [provenance(ds, name), ""] + body


def update_card(path: str, root: str, cache: dict, skip_missing: bool = False,
                horizon_s: float = DEFAULT_HORIZON_S, fa: float = DEFAULT_FALSE_ALARMS_PER_HOUR,
                kinds=KINDS) -> list[str]:
    """Rewrite every block of one card whose kind is in ``kinds`` (the others are left as
    they are); the names of the datasets it could not find."""
    with open(path) as f:
        text = f.read()
    missing = []

    def replace(match):
        spec = match["spec"].split()
        if len(spec) != 2 or spec[0] not in KINDS:
            raise CardError(f"{path}: block '{match['spec']}': expected '<kind> <dataset>', kind one of "
                            f"{', '.join(KINDS)}")
        kind, name = spec
        if kind not in kinds:
            return match[0]
        folder = os.path.join(root, name)
        try:
            lines = write_block(kind, folder, name, cache, horizon_s, fa)
        except (FileNotFoundError, DatasetError) as e:
            if not skip_missing:
                raise CardError(f"{path}: block '{kind} {name}': {e}") from None
            missing.append(name)
            return match[0]
        return match["open"] + "\n".join(lines) + "\n" + match["close"]

    new = BLOCK.sub(replace, text)
    if new != text:
        tmp = path + ".partial"
        with open(tmp, "w") as f:
            f.write(new)
        os.replace(tmp, path)
    return missing


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m drinsgen.evaluate.cards", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cards", nargs="*", help="card files (default: every datasets/cards/*.md)")
    ap.add_argument("--datasets", default="datasets", help="the folder holding the datasets (default: datasets)")
    ap.add_argument("--skip-missing", action="store_true", help="leave the blocks of missing datasets as they are")
    ap.add_argument("--horizon-h", type=float, default=DEFAULT_HORIZON_S / 3600.0, help="H (h), default 4")
    ap.add_argument("--kinds", default=",".join(KINDS), type=comma_choices(KINDS, "kinds"),
                    help=f"only the blocks of these kinds, comma-separated (default: all: {','.join(KINDS)})")
    args = ap.parse_args(argv)
    cards = args.cards or sorted(glob.glob(os.path.join("datasets", "cards", "*.md")))
    if not cards:
        print("cards: no card files (run from the repository root, or name them)", file=sys.stderr)
        return 2
    cache, missing = {}, []
    try:
        for card in cards:
            gone = update_card(card, args.datasets, cache, args.skip_missing, args.horizon_h * 3600.0,
                               kinds=args.kinds)
            missing += [f"{card}: {g}" for g in gone]
            print(f"{card}: written" + (f" (left as they were: {', '.join(gone)})" if gone else ""))
    except CardError as e:
        print(f"cards: {e}", file=sys.stderr)
        return 1
    return 1 if missing else 0


__all__ = ["BLOCK", "KINDS", "CardError", "update_card", "write_block", "provenance", "split_sizes",
           "main"]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
