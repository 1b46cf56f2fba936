import os
import subprocess
import sys

import numba
import pytest
import torch
from drinsgen.conf import CONFIG_DIR
from hydra import compose, initialize_config_dir

import drinsgen.kernels.compiler  # noqa: F401  (first: the code generator's settings)
import drinsgen.schema  # noqa: F401  (registers config_schema before Hydra composes)
from drinsgen.config import build_run_config

# pyproject's addopts run one pytest-xdist worker per core: each worker's PyTorch and Numba
# thread pools get its share of the cores (two pools of two on two cores ran slower)
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
THREADS = max(1, min(2, (os.cpu_count() or 1) // _WORKERS))
torch.set_num_threads(THREADS)
numba.set_num_threads(min(THREADS, numba.config.NUMBA_NUM_THREADS))


def compose_config(*overrides):
    """The app's configuration with command-line style overrides (Hydra compose API)."""
    with initialize_config_dir(CONFIG_DIR, version_base="1.3"):
        return compose("config", overrides=list(overrides))


def run_config(*overrides, output_dir="/tmp/unused"):
    cfg = compose_config(f"output_dir={output_dir}", "progress=off", *overrides)
    return build_run_config(cfg)


def stages(backend="auto", form="auto", dtype=torch.float64):
    """The stages' implementations for ``backend`` and the filter's ``form`` in ``dtype`` on
    the CPU (:func:`drinsgen.implementation.implementation`), as a run resolves them."""
    from drinsgen.implementation import implementation
    return implementation(backend, "cpu", form, dtype)


def generated_dataset(tmp_path_factory, name, *overrides):
    """A one-shard dataset of the configuration ``overrides``, generated into a new folder
    ``name`` of the session's temporary tree, opened."""
    from drinsgen.io.data import open_dataset
    from drinsgen.pipeline import run_shard
    out = tmp_path_factory.mktemp(name)
    run_shard(run_config(*overrides, output_dir=str(out)))
    return open_dataset(str(out))


@pytest.fixture
def make_run_config(tmp_path):
    def make(*overrides):
        return run_config(*overrides, output_dir=str(tmp_path / "ds"))
    return make


@pytest.fixture
def one_thread():
    """One PyTorch thread, the manifests' setting (with more, ATen splits an elementwise
    pass between threads at a point that depends on the array's length, and its vector
    loops' remainders then fall elsewhere)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.hookimpl(tryfirst=True)
def pytest_sessionstart(session):
    """Before a parallel session's workers start (here, in the controller; workers have
    ``workerinput``): the kernels compiled side by side (``tests/compile_kernels.py``), both
    cores busy.  (Started beside the workers instead, four processes shared the two cores
    and the cold suite ran about 1.5 min longer, one run each.)  A failure there is left
    for the tests to report: they then compile what they need.

    Only for the whole suite (no paths on the command line, or the tests folder itself): a
    run of a few files compiles just the kernels its tests call, when they first call them,
    and says so."""
    config = session.config
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    tests = config.rootpath / "tests"
    named = [a.split("::")[0] for a in config.args]
    if named and any(os.path.abspath(a) != str(tests) for a in named):
        print("\ndrinsgen tests: the kernels these tests call compile when first called "
              "(a minute or two from an empty cache, then cached in drinsgen/kernels/__pycache__)",
              file=sys.stderr)
        return
    from compile_kernels import start
    for p in start():
        try:
            p.wait(timeout=900)
        except subprocess.TimeoutExpired:
            p.kill()


#: the longest files, longest first (on the 2-core development machine, one process, the
#: kernels cached, 2026-12-20: about 140, 135, 90, 85, 50, 50, 50, 40 and 32 s; the
#: strapdown file took 190 s before 0.8.3 sampled the IMU in blocks)
LONGEST = ["test_readme.py", "test_slurm.py", "estimation/test_filter.py",
           "truth/test_strapdown.py", "estimation/test_filter_stress.py",
           "io/test_storage.py", "io/test_manifest.py", "detection/test_detect_cli.py",
           "test_install.py"]


def pytest_collection_modifyitems(config, items):
    """The longest files first: pytest-xdist hands whole files to the workers in this order
    (pyproject's ``--dist loadfile``), so the short files fill in around the long ones
    instead of a long one ending the run."""
    tests = config.rootpath / "tests"
    rank = {tests / name: k for k, name in enumerate(LONGEST)}
    items.sort(key=lambda item: rank.get(item.path, len(LONGEST)))


def swallowed_ctrl_c():
    """Deliver SIGINT to this process inside a weakref callback, where Python reports an
    exception as "ignored" and goes on; returns what the unraisable hook saw."""
    import signal
    import weakref

    seen = []
    hook, sys.unraisablehook = sys.unraisablehook, seen.append

    class Node:
        pass

    def callback(_ref):
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(10_000):  # bytecodes, so that the handler runs inside the callback
            pass

    node = Node()
    ref = weakref.ref(node, callback)  # noqa: F841 (the callback needs the reference alive)
    try:
        del node
    finally:
        sys.unraisablehook = hook
    return [s.exc_type for s in seen]
