"""Every ```bash and ```python block of README.md runs, at small sizes, in a fresh folder.

drinsgen commands get SMALL in place of the README's values for those keys, which keeps
the README's other overrides and shrinks the run; the lines listed in SKIP are not run, each for
the reason given.
"""

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BIN = Path(sys.executable).parent

SMALL = ["n_trajectories=4", "duration_h=0.5", "faults.onset_window_h=[0.1,0.2]",
         "filter.calibration_trajectories=2", "filter.calibration_h=0.5",
         "filter.calibration_skip_h=0.1", "progress=off"]

_SLURM_DEMO = "the real-SLURM demo: tests/test_slurm.py runs it on a local cluster"
#: a line's start → why it is not run here
SKIP = {
    "python3 -m venv": "makes the environment the tests already run in",
    "pip install": "installs packages: tests/test_install.py covers the install",
    "python -m pytest": "the test suite itself",
    "drinsgen -m shard='range(0,64)' hydra/launcher=slurm": "needs a SLURM cluster",
    "drinsgen -m experiment=paper_table2 n_trajectories=1000": "needs a SLURM cluster",
    "drinsgen -m experiment=paper_table2": "a joblib sweep: too slow for CI here (joblib workers "
        "each import torch); tests/io/test_storage.py runs a joblib multirun",
    "sudo scripts/slurm-local-cluster": _SLURM_DEMO,
    'eval "$(scripts/slurm-local-cluster env)"': _SLURM_DEMO,
    "python -m drinsgen -m faults=paper_mc": _SLURM_DEMO,
    "drinseval dataset=/tmp/slurm-demo": _SLURM_DEMO,
    "drinsgen-verify": "this run's datasets are shrunk, so they are not the manifest's: "
        "tests/io/test_manifest.py regenerates mini and verifies it, and runs the ML loop on it",
}


def blocks(text=None):
    text = README.read_text() if text is None else text
    return re.findall(r"```(bash|python)\n(.*?)```", text, flags=re.S)


def section(title):
    """The blocks of README.md's section ``## title``, in order."""
    text = README.read_text()
    start = text.index(f"\n## {title}\n")
    end = text.find("\n## ", start + 1)
    return blocks(text[start:end if end >= 0 else None])


def _env():
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', '')}"
    return env


def _command(line):
    """A README command line as argv, shrunk; None with a reason when it is skipped."""
    line = line.split("   #")[0].split("  #")[0].strip()
    for start, why in SKIP.items():
        if line.startswith(start):
            return None, why
    argv = shlex.split(line)
    if argv[0] == "drinsgen":
        multirun = "-m" in argv
        small = dict(a.split("=", 1) for a in SMALL)
        keep = [a for a in argv if a.split("=", 1)[0] not in small]  # Hydra refuses a key twice
        argv = keep + SMALL
        if multirun:  # two shards of the sweep, not eight
            argv = [re.sub(r"^shard=range\(0,\d+\)$", "shard=range(0,2)", a) for a in argv]
    return argv, None


@pytest.mark.slow
def test_readme_blocks_run(tmp_path):
    env = _env()
    found = blocks()
    assert [lang for lang, _ in found].count("python") >= 2
    skipped, ran, matched = [], [], set()
    # the Python block reads what the bash blocks wrote: run them in README order
    for lang, body in found:
        if lang == "python":
            code = body
            if "loader = " in body:  # the Data block: its loader yields batches
                code += "\nassert len(next(iter(loader))['d']) > 0\n"
            r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                               capture_output=True, text=True, timeout=120)
            assert r.returncode == 0, f"README python block failed:\n{body}\n{r.stderr}"
            ran.append("python block")
            continue
        for line in body.replace("\\\n", " ").splitlines():  # continuation lines joined
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            argv, why = _command(line)
            if argv is None:
                skipped.append((line.strip(), why))
                matched.add(next(k for k in SKIP if line.split("   #")[0].strip().startswith(k)))
                continue
            r = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True,
                               timeout=300)
            assert r.returncode == 0, f"README line failed: {line}\n{r.stdout}\n{r.stderr}"
            ran.append(line.strip())
    assert matched == set(SKIP), set(SKIP) - matched  # every listed skip still matches a line
    assert (tmp_path / "datasets" / "default" / "shard-00000.h5").exists()
    assert (tmp_path / "evaluation" / "default" / "report.md").exists()
    # "Score your own detector": the predictions file is in the leaderboard
    mine = json.loads((tmp_path / "evaluation" / "mine" / "metrics.json").read_text())
    assert {"rnstf_bayes", "mean_square_residual"} <= {w["detector"] for w in mine["leaderboard"]}
    # "Write a detector": so is the one on the raw observations
    z = json.loads((tmp_path / "evaluation" / "z_change" / "metrics.json").read_text())
    assert {"rnstf_bayes", "z_change"} <= {w["detector"] for w in z["leaderboard"]}
    # the sweep recipe: one folder per threshold, named by the swept key, not nested
    sweep = sorted(p.name for p in (tmp_path / "datasets" / "sweep").iterdir())
    assert len(sweep) == 2 and all(n.startswith("diagnosis.threshold=") for n in sweep), sweep
    assert all(list((tmp_path / "datasets" / "sweep" / n).glob("shard-*.h5")) for n in sweep)
    print("ran:", *ran, "skipped:", *(f"{line}  ({why})" for line, why in skipped), sep="\n  ")


@pytest.mark.slow
def test_readme_write_a_detector(tmp_path):
    """"Write a detector" as written, on the quick start's dataset (shrunk like the rest):
    at most ten lines of code besides the imports; its predictions file is accepted (its
    alarms, times and score agree) and ranked beside the paper's detector."""
    env = _env()
    quick = next(line for line in blocks()[0][1].splitlines() if line.startswith("drinsgen"))
    argv, _ = _command(quick)
    r = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f"{quick}\n{r.stdout}\n{r.stderr}"
    (lang, code), (lang_score, score) = section("Write a detector")[:2]
    assert (lang, lang_score) == ("python", "bash")
    assert 'ds.series("observations/z")' in code and "ds.observation_sigma" in code
    user = [line for line in code.splitlines()
            if line.strip() and not line.startswith(("import ", "from "))]
    assert len(user) <= 10, user
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"README python block failed:\n{code}\n{r.stderr}"
    (line,) = [line for line in score.splitlines() if line.strip()]
    argv, why = _command(line)
    assert argv[0] == "drinseval" and why is None, line
    r = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f"README line failed: {line}\n{r.stdout}\n{r.stderr}"
    out = dict(a.split("=", 1) for a in argv[1:])["output_dir"]
    metrics = json.loads((tmp_path / out / "metrics.json").read_text())
    board = {w["detector"]: w for w in metrics["leaderboard"]}
    assert {"rnstf_bayes", "z_change"} <= set(board), list(board)
    assert board["z_change"]["isolates"] is False
    assert "z_change" in (tmp_path / out / "report.md").read_text()
