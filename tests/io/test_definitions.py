"""The stored definitions that every CPU must write alike: the operating curve's levels."""

import json
import os
import subprocess
import sys

import numpy as np

from drinsgen.io.definitions import PASSAGE_LEVELS


def test_the_curve_levels_are_twenty_a_decade_from_a_tenth_to_a_hundred():
    assert PASSAGE_LEVELS.shape == (61,) and PASSAGE_LEVELS[0] == 0.1 and PASSAGE_LEVELS[-1] == 100.0
    assert PASSAGE_LEVELS[20] == 1.0 and PASSAGE_LEVELS[40] == 10.0
    ratio = PASSAGE_LEVELS[1:] / PASSAGE_LEVELS[:-1]
    assert np.allclose(ratio, 10.0 ** 0.05, rtol=4e-16 * 8, atol=0)


def test_the_curve_levels_do_not_depend_on_numpys_simd():
    """The levels are stored in every detector record and digested by the manifests: on an
    AVX-512 CPU ``np.geomspace`` rounded 5 of them differently and the shipped manifests
    failed to verify there.  Here the levels are made again with every SIMD extension numpy
    dispatches to switched off (on this CPU); they must be the same numbers."""
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # numpy 1
        from numpy.core import _multiarray_umath as umath

    found = [f for f in umath.__cpu_dispatch__ if umath.__cpu_features__.get(f)]
    env = {**os.environ, "NPY_DISABLE_CPU_FEATURES": " ".join(found)}
    out = subprocess.run([sys.executable, "-c", "import json; from drinsgen.io.definitions import "
                          "PASSAGE_LEVELS as L; print(json.dumps([x.hex() for x in L.tolist()]))"],
                         env=env, capture_output=True, text=True, check=True)
    plain = [float.fromhex(x) for x in json.loads(out.stdout)]
    assert plain == PASSAGE_LEVELS.tolist()
