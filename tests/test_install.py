"""A non-editable install works from anywhere, and leaves Hugging Face's ``evaluate`` alone.

Cheap enough for CI: the wheel is installed with --no-deps into a fresh venv that sees the
running environment's packages (torch, numba, h5py, ...) through a .pth file, written after
the installs so that pip never sees (or touches) the outer environment's drinsgen.
"""

import os
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _run(cmd, cwd, env, timeout=300):
    r = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True,
                       timeout=timeout)
    return r


@pytest.mark.slow
def test_wheel_install_runs_from_elsewhere(tmp_path):
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PIP_REQUIRE_VIRTUALENV", "HYDRA_FULL_ERROR")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    wheels = tmp_path / "wheels"
    try:  # build with the running environment's setuptools when it has one (no download)
        import setuptools  # noqa: F401
        isolation = ["--no-build-isolation"]
    except ImportError:
        isolation = []
    r = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", *isolation, "-q",
              "-w", wheels, REPO], cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr
    (wheel,) = wheels.glob("drinsgen-*.whl")

    root = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(root)
    bindir = root / ("Scripts" if os.name == "nt" else "bin")
    py = bindir / "python"
    r = _run([py, "-m", "pip", "install", "-q", "--no-deps", wheel], cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr
    hf = _run([py, "-m", "pip", "install", "-q", "--no-deps", "evaluate"], cwd=tmp_path, env=env)

    site = Path(_run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                     cwd=tmp_path, env=env).stdout.strip())
    outer = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "_outer_env.pth").write_text("\n".join(sorted(outer)) + "\n")

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    r = _run([py, "-c", "import drinsgen, drinsgen.evaluate, drinsgen.conf as c, os; "
              "print(drinsgen.__file__); print(drinsgen.evaluate.__file__); "
              "print(os.path.exists(os.path.join(c.CONFIG_DIR, 'hydra', 'help', 'drinsgen.yaml')))"],
             cwd=elsewhere, env=env)
    assert r.returncode == 0, r.stderr
    for line in r.stdout.splitlines()[:2]:
        assert Path(line).is_relative_to(site), r.stdout  # the installed copy, not the repo
    assert r.stdout.splitlines()[2] == "True"

    # the smallest real run of both commands: torch backend (no Numba compilation in a fresh
    # install), a few short trajectories, a short calibration run
    ds, ev = tmp_path / "wq", tmp_path / "wqe"
    r = _run([bindir / "drinsgen", "experiment=quick", f"output_dir={ds}", "backend=torch",
              "n_trajectories=4", "duration_h=0.5", "faults.onset_window_h=[0.1,0.2]",
              "filter.calibration_trajectories=2", "filter.calibration_h=0.5",
              "filter.calibration_skip_h=0.1", "progress=off", "threads=2"], cwd=elsewhere, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (ds / "shard-00000.h5").exists()
    r = _run([bindir / "drinseval", f"dataset={ds}", f"output_dir={ev}", "figures=false"],
             cwd=elsewhere, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (ev / "metrics.json").exists() and (ev / "report.md").exists()
    pred = tmp_path / "wq-bayes.h5"
    r = _run([bindir / "drinsgen-detect", f"dataset={ds}", "detector=rnstf_bayes", f"output={pred}"],
             cwd=elsewhere, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert pred.exists()
    r = _run([bindir / "drinsgen", "--help"], cwd=elsewhere, env=env)
    assert "experiment=paper_table2" in r.stdout, r.stdout + r.stderr

    if hf.returncode != 0:
        pytest.skip(f"Hugging Face's evaluate not installable (PyPI unreachable?): "
                    f"{hf.stderr.strip().splitlines()[-1:]}")
    # `import evaluate` would need HF's dependencies; where it resolves is the point
    r = _run([py, "-c", "import importlib.util as u; print(u.find_spec('evaluate').origin)"],
             cwd=elsewhere, env=env)
    origin = Path(r.stdout.strip())
    assert origin == site / "evaluate" / "__init__.py", r.stdout + r.stderr
    assert "drinsgen" not in origin.read_text()[:2000]
