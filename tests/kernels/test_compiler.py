"""Compiler settings reach every kernel, however it is first called."""

import os
import platform
import subprocess
import sys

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
TruthSimulator(rc.scenario, range(20)).step_chunk(nominal.chunk(0, 5), keep_truth=False)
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
