"""What the report and figures claim: the false-alarm bound, the matched-rate and pairwise
figures, the paper comparison only for the paper's design, the trace panels, and multirun
folders followed to their datasets."""

import math
import os

import numpy as np
import pytest
import yaml
from conftest import compose_config
from omegaconf import OmegaConf
from hand_built import RUNS, many_runs, table_of, write_dataset

from drinsgen.evaluate import plots
from drinsgen.evaluate.app import evaluate
from drinsgen.evaluate.metrics import compute_metrics, run_table
from drinsgen.evaluate.stats import poisson_upper_bound
from drinsgen.evaluate.paper import design_differences
from drinsgen.evaluate.protocol import Runs
from drinsgen.io.data import open_dataset, open_datasets

PAPER = ("experiment=paper_table2",)


def _config(*overrides):
    """A composed config as plain data, the way a shard stores it."""
    return OmegaConf.to_container(compose_config(*overrides, "output_dir=/x"), enum_to_str=True)


# --- 1. false-alarm rate: the upper bound, not a made-up floor ------------------------------

def test_poisson_upper_bound_is_the_chi2_quantile():
    chi2 = pytest.importorskip("scipy.stats").chi2
    assert poisson_upper_bound(0, 184.0) == pytest.approx(-math.log(0.05) / 184.0, rel=1e-12)
    assert poisson_upper_bound(0, 184.0) == pytest.approx(3.0 / 184.0, rel=2e-3)
    for k in (1, 2, 7, 50, 3000):
        assert poisson_upper_bound(k, 184.0) == pytest.approx(chi2.ppf(0.95, 2 * k + 2) / 368.0, rel=1e-9)
    assert poisson_upper_bound(3, 0.0) is None


def _capture(monkeypatch):
    figs = []
    monkeypatch.setattr(plots, "_save", lambda fig, path, rect=None: figs.append(fig) or path)
    return figs


def test_the_matched_rate_figure_marks_p_star_the_chosen_level_and_chance(tmp_path, monkeypatch):
    write_dataset(tmp_path / "ds", many_runs())
    m = compute_metrics(open_dataset(str(tmp_path / "ds")))
    figs = _capture(monkeypatch)
    plots.matched_fa_figure({"primary": m}, str(tmp_path / "f.png"), "hand-built")
    ax = figs[0].axes[0]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    fa = m["detection_at_false_alarm_rate"]
    assert f"primary: {100 * fa['detection_rate']:.1f} % at p*" in legend and "chance (a clock)" in legend
    assert f"p* = {fa['target_share']:.3g}" in legend
    dot = ax.lines[1]
    assert (dot.get_xdata()[0], dot.get_ydata()[0]) == (fa["false_share"], fa["detection_rate"])
    assert fa["detection_rate"] == 0.75  # the 36 of 48 fault runs the primary detects
    assert "false-alarm probability" in ax.get_xlabel() and "within H" in ax.get_ylabel()


def test_the_pairwise_figure_shows_the_holm_adjusted_p_values(tmp_path):
    import json

    import matplotlib.image as mpimg
    write_dataset(tmp_path / "ds", many_runs())
    out = tmp_path / "eval"
    evaluate(str(tmp_path / "ds"), str(out), figures=True)
    m = json.loads((out / "metrics.json").read_text())
    assert m["comparisons"]["n_pairs"] == 0  # one detector: nothing to compare, no figure
    assert not (out / "figures" / "pairwise.png").exists()
    assert "`pairwise.png` (one detector: no pair to compare)" in (out / "report.md").read_text()
    comparisons = {"alpha": 0.05, "pairs": [{"a": "x", "b": "y", "detection_at_fa": {"p_holm": 0.01}},
                                            {"a": "x", "b": "z", "detection_at_fa": {"p_holm": 0.5}},
                                            {"a": "y", "b": "z", "detection_at_fa": {"p_holm": 1.0}}]}
    path = plots.pairwise_figure(comparisons, ["x", "y", "z"], str(tmp_path / "p.png"), "hand-built")
    assert mpimg.imread(path).shape[0] > 100


# --- 2. the trace figure: units, the classes, labelled axes ---------------------------------

def test_trace_titles_carry_units():
    assert plots.fault_title(1, 0.1) == "gyro1_y fault of 0.1 °/h"
    assert plots.fault_title(9, 2000.0) == "acc2_x fault of 2000 µg"
    # another kind is named, in its own unit (a scale-factor step in ppm, not °/h)
    assert plots.fault_title(3, 1351.05, "sf_step") == "gyro2_x sf_step fault of 1351.05 ppm"
    assert plots.fault_title(10, 2.5, "noise") == "acc2_y noise fault of 2.5 x density"
    assert plots.fault_title(0, 0.02, "random_walk") == "gyro1_x random_walk fault of 0.02 °/h at 1 h"


def test_traces_show_every_magnitude_per_sensor_type(tmp_path, monkeypatch):
    write_dataset(tmp_path / "ds")
    ds = open_dataset(str(tmp_path / "ds"))
    r = run_table(ds)
    runs = plots.trace_runs(r)
    # RUNS: gyros of 0.1 and 0.2 °/h, accelerometers of 1000 and 2000 µg, then a fault-free run
    assert runs == [0, 2, 1, 3, 4]
    figs = _capture(monkeypatch)
    plots.traces_figure(ds, r, str(tmp_path / "t.png"))
    panels = [ax for ax in figs[0].axes if ax.get_visible()]
    assert len(panels) == 5
    for ax in panels:
        assert ax.get_xlabel() == "time since navigation start (h)"
        assert ax.get_ylabel() == "diagnosis function d"
    titles = [ax.get_title() for ax in panels]
    assert "run 0: gyro1_x fault of 0.1 °/h" in titles and "run 3: acc1_x fault of 2000 µg" in titles
    caption = " ".join(t.get_text() for t in figs[0].texts)
    assert "modified-Bayes statistic, dimensionless" in caption and "threshold" in caption


def test_trace_runs_pick_smallest_middle_largest():
    mags = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 1000.0])
    onsets = np.array([100.0] * 6 + [np.inf])
    runs = Runs(onsets, np.isfinite(onsets), np.array([3600.0]), 3600.0, np.arange(7))
    r = table_of(runs, [0, 1, 2, 3, 4, 6, -1], np.append(mags, np.nan))
    assert plots.trace_runs(r) == [0, 2, 4, 5, 6]


# --- 3. the paper's Table 2 only for the paper's design; delay defined ----------------------

def test_paper_design_is_read_from_the_config():
    assert design_differences(_config(*PAPER)) == []
    diff = design_differences(_config("experiment=quick"))
    assert any("duration 2.0 h" in d for d in diff) and any("onset window" in d for d in diff)
    assert design_differences(_config())  # the 3 h default
    diff = design_differences(_config(*PAPER, "faults=single"))
    assert any("fault mode" in d for d in diff)
    assert any("filter 'kf'" in d for d in design_differences(_config(*PAPER, "filter=kf")))
    assert any("threshold" in d for d in design_differences(_config(*PAPER, "diagnosis.threshold=50")))
    assert design_differences(_config(*PAPER, "faults.sign=random")) == ["fault sign 'random', not 'positive'"]


def test_table2_gives_a_class_the_mean_over_its_magnitudes():
    """Both signs of a class are two magnitudes: the class's cell is the mean over the
    correct runs of both (the column means agree with it), not the last magnitude's."""
    from drinsgen.evaluate.report import table2_markdown
    m = {"table2": {"gyro1_x": {"0.1": {"runs": 1, "correct": 1, "delay_s_mean": 500.0, "class": 1},
                                "-0.1": {"runs": 3, "correct": 3, "delay_s_mean": 1500.0, "class": 1},
                                "0.3": {"runs": 2, "correct": 0, "delay_s_mean": None, "class": 3}}}}
    row = next(line for line in table2_markdown(m) if line.startswith("| gyro1_x"))
    assert row.startswith("| gyro1_x | 1250.0 | – | – | 4/6 |")
    assert any(line.startswith("| **mean, gyros** | 1250.0 | – | – |") for line in table2_markdown(m))


def test_report_compares_with_table2_only_for_the_paper_design(tmp_path):
    write_dataset(tmp_path / "other")
    evaluate(str(tmp_path / "other"), str(tmp_path / "e1"), figures=False)
    other = (tmp_path / "e1" / "report.md").read_text()
    assert "## The paper's Table 2" not in other and "357/360" not in other
    assert "No comparison with the paper's Table 2" in other and "duration 1.0 h, not 72 h" in other
    write_dataset(tmp_path / "paper", design=PAPER)
    evaluate(str(tmp_path / "paper"), str(tmp_path / "e2"), figures=False)
    paper = (tmp_path / "e2" / "report.md").read_text()
    assert "## The paper's Table 2" in paper and "(paper: 357/360 = 99.17 %)" in paper
    for report in (other, paper):
        assert "Delay = the first alarm's time − the labelled onset, over the fault runs detected within H" in report
        assert "fault runs whose first alarm came before the onset (false alarms)" in report
        assert "one-sided 95 % Poisson upper bound" in report


# --- 4. a multirun folder is followed to its jobs' output_dir -------------------------------

def _fake_job(job_dir, cwd, shard, output_dir="${hydra:runtime.cwd}/ds"):
    """A job folder as Hydra writes it: .hydra/config.yaml unresolved, hydra.yaml with the cwd."""
    cfg = _config("experiment=quick", f"shard={shard}")
    cfg["output_dir"] = output_dir
    os.makedirs(job_dir / ".hydra")
    (job_dir / ".hydra" / "config.yaml").write_text(yaml.safe_dump(cfg))
    (job_dir / ".hydra" / "hydra.yaml").write_text(yaml.safe_dump(
        {"hydra": {"runtime": {"cwd": str(cwd), "output_dir": str(job_dir)}}}))


def test_a_multirun_folder_is_followed_to_its_datasets(tmp_path):
    write_dataset(tmp_path / "ds", shard=0)
    write_dataset(tmp_path / "ds", shard=1)
    mr = tmp_path / "multirun" / "2026-01-01" / "12-00-00"
    (mr).mkdir(parents=True)
    (mr / "multirun.yaml").write_text("hydra: {}\n")
    _fake_job(mr / "0", tmp_path, 0)
    _fake_job(mr / "1", tmp_path, 1, output_dir=str(tmp_path / "ds"))  # a literal path too
    (found,) = open_datasets(str(mr))
    assert found.paths == [str(tmp_path / "ds" / "shard-00000.h5"), str(tmp_path / "ds" / "shard-00001.h5")]
    res = evaluate(str(mr), str(tmp_path / "eval"), figures=False)
    assert res["n_runs"] == 2 * len(RUNS)


def test_a_job_whose_output_dir_has_no_shard_is_named(tmp_path):
    write_dataset(tmp_path / "ds", shard=0)
    mr = tmp_path / "mr"
    _fake_job(mr / "0", tmp_path, 0)
    _fake_job(mr / "1", tmp_path, 1)
    with pytest.raises(FileNotFoundError, match=r"mr/1: this job's output_dir .*/ds .*holds no shard shard-00001.h5"):
        open_datasets(str(mr))
