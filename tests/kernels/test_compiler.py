"""Compiler settings reach every kernel, however it is first called."""

import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest
from numba.core.codegen import get_host_cpu_features

#: compile the truth kernel from scratch (a fresh cache), called as the truth simulator
#: calls it, outside any context of the caller's, and count the double-precision arithmetic
#: instructions of its tile loop: packed (SIMD over the lanes) and scalar
_COUNT = r"""
import re, sys
sys.path.insert(0, {tests!r})
from conftest import run_config
from drinsgen.kernels import truth
from drinsgen.model.nominal import NominalModel
from drinsgen.truth.error_state import TruthSimulator
rc = run_config("duration_h=0.01", "faults=none")
nominal = NominalModel(rc.scenario)
TruthSimulator(rc.scenario, range(20), steps=rc.implementation.truth).step_chunk(nominal.chunk(0, 5), keep_truth=False)
asm = "\n".join(truth._truth_tile.inspect_asm().values())
ops = r"v(?:add|sub|mul|div|fmadd\w*|fmsub\w*|fnmadd\w*)"
print(len(re.findall(ops + r"pd\s+%[yz]mm", asm)), len(re.findall(ops + r"sd\b", asm)))
"""


@pytest.mark.slow
@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64")
                    or "+avx2" not in get_host_cpu_features().split(","),
                    reason="counts x86 AVX instructions")
def test_the_truth_kernel_is_vectorised_over_its_lanes(tmp_path):
    tests = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    out = subprocess.run([sys.executable, "-c", _COUNT.format(tests=tests)], env=env,
                         capture_output=True, text=True, check=True)
    packed, scalar = map(int, out.stdout.split()[-2:])
    # compiled without the SLP vectoriser the tile loop was 0 packed and 406 scalar
    # instructions; with it, 39 packed and 6 scalar on an AVX-512 machine (drinsgen 0.4.0
    # against 0.5.0), 38 and 10 with AVX2 (an AMD EPYC, 0.8.1)
    assert packed > 2 * scalar, (packed, scalar)


#: a module with a kernel and the helper it calls, compiled into the cache next to it
_MODULE = '''
import numpy as np
from drinsgen.kernels.compiler import helper, kernel

@helper()
def _halve(x):
    return 0.5 * x

@kernel()
def scaled_sum(a):
    s = a[0] - a[0]
    for i in range(a.shape[0]):
        s += _halve(a[i])
    return s
'''
_CALL = """
import sys
import numpy as np
sys.path.insert(0, {folder!r})
from with_a_kernel import scaled_sum
sums = [scaled_sum(np.arange(4, dtype=d)) for d in {dtypes!r}]
print(*sums, sum(scaled_sum.dispatcher.stats.cache_hits.values()))
"""


def test_a_kernel_compiles_in_one_process_at_a_time(tmp_path):
    """Numba's cache is not safe for two processes compiling one function at once (each
    numbers its new entry after those it read: both can write entry 1).  While another
    process holds a kernel's compile lock, a process that needs a new signature of it
    waits; once the lock is free it compiles, and a third process loads both signatures
    from the cache (no compilation), each with its own result.  Helpers leave no cache
    entries of their own (two kernels sharing one would write its index under two
    different locks)."""
    from filelock import FileLock
    (tmp_path / "with_a_kernel.py").write_text(_MODULE)
    sys.path.insert(0, str(tmp_path))
    try:
        import with_a_kernel
    finally:
        sys.path.remove(str(tmp_path))
    lock_path = Path(with_a_kernel.scaled_sum.dispatcher.compile_lock)
    lock = FileLock(lock_path)

    def call(*dtypes):
        return subprocess.Popen([sys.executable, "-c", _CALL.format(folder=str(tmp_path),
                                                                    dtypes=dtypes)],
                                stdout=subprocess.PIPE, text=True)
    with lock:
        waiting = call("float64")
        with pytest.raises(subprocess.TimeoutExpired):
            waiting.wait(timeout=15)  # unlocked, it imports and compiles in a few seconds
    assert waiting.wait(timeout=120) == 0 and waiting.stdout.read().split() == ["3.0", "0"]
    second = call("float32")
    assert second.wait(timeout=120) == 0 and second.stdout.read().split() == ["3.0", "0"]
    cache = lock_path.parent  # next to the module, or under NUMBA_CACHE_DIR
    assert [p.name.split("-")[0] for p in cache.glob("*.nbi")] == ["with_a_kernel.scaled_sum"]
    assert len(list(cache.glob("*.nbc"))) == 2
    third = call("float64", "float32")
    assert third.wait(timeout=120) == 0 and third.stdout.read().split() == ["3.0", "3.0", "2"]


def test_the_vectoriser_stays_on_until_the_last_thread_inside_leaves():
    """Two threads in ``slp_vectorised`` at once (the pipeline's truth one chunk ahead of
    its filters): the first to leave does not switch the vectoriser off under the other;
    the last restores the setting it found."""
    import threading

    from numba.core import config

    from drinsgen.kernels.compiler import slp_vectorised
    before = config.SLP_VECTORIZE
    inside, leave, seen = threading.Event(), threading.Event(), []

    def other():
        with slp_vectorised():
            inside.set()
            leave.wait(10)
            seen.append(config.SLP_VECTORIZE)

    config.SLP_VECTORIZE = 0
    try:
        t = threading.Thread(target=other)
        with slp_vectorised():
            t.start()
            assert inside.wait(10)
        assert config.SLP_VECTORIZE == 1  # the other thread is still inside
        leave.set()
        t.join(10)
        assert seen == [1] and config.SLP_VECTORIZE == 0
    finally:
        config.SLP_VECTORIZE = before
