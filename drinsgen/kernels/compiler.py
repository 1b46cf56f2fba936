"""The compiler settings of every kernel, in one place.

Every kernel module imports this first (through :mod:`.lanes` or directly) and defines its
entry points with :func:`kernel` and its helpers with :func:`helper`; nothing else in the
package touches Numba's configuration.

Numba compiles with the SLP vectoriser switched off by default (numba PR #8852, after
miscompilations in older LLVM); :func:`slp_vectorised` switches it on while our kernels
compile.  Every kernel stays tested against its PyTorch reference, and the arithmetic is
IEEE arithmetic in the order written, with no reassociation: plain operations, and fused
multiply-adds only where a helper asks for them (``fused_*``, :func:`fma`), so a lane's
bits do not depend on the lane, the tile, the number of lanes or whether the compiler
vectorised a line.

Vector width.  On AVX-512 machines LLVM still prefers 256-bit vectors (its
``prefer-256-bit`` tuning, chosen for older Xeons that lower their clock on 512-bit
instructions).  Importing this module, which every kernel module does before it defines a
kernel, calls :func:`prefer_512_bit_vectors`.  Measured on the development machine (one
run each, same bits): 512-bit vectors made the float64 pipeline 1.15-1.2× faster; 16 lanes
instead of 8 made the float32 filter 1.3× and the float64 filter 1.03× faster (8 lanes:
one float64 register per lane vector, but half a float32 one).

A kernel defined with :func:`kernel` is compiled, and called, with the SLP vectoriser on
(:func:`slp_vectorised`), whoever calls it and whenever it is first compiled: with the
setting left to the caller, a kernel that happened to compile outside the context was
cached as scalar code (the truth kernel's tile loop in 0.4.0, compiled from a fresh cache:
0 packed and 406 scalar double-precision arithmetic instructions; 39 packed and 6 scalar
now, which ``tests/kernels/test_compiler.py`` checks).
"""

from __future__ import annotations

import contextlib
import functools
import os
import tempfile
import threading

import numba.core.config
from numba.core.codegen import get_host_cpu_features
from numba.core.registry import cpu_target

#: every kernel entry point: cached on disk next to its module (``__pycache__``), NumPy's
#: error model (no exception machinery in the loops), no bounds checks
FLAGS = dict(cache=True, error_model="numpy", boundscheck=False)
#: helpers, the lane vectors' and elementary functions' included: the same, but not cached
#: on their own (a kernel's cache entry holds the helpers' code it was linked with; see
#: :func:`serialised_compilation` for why they have none).  Each is compiled once per
#: signature as a function of its own, and LLVM inlines the small ones into the kernels
#: that call them when it optimises the linked module; Numba's own inlining
#: (``inline="always"``, until 0.8.3) copied and re-analysed their IR at every call site,
#: which gave the same machine code (the same bits and speed) in three times the compile
#: time: the float32 square-root filter 63-74 s against 21 s on the development machine
HELPER_FLAGS = dict(FLAGS, cache=False)


def prefer_512_bit_vectors() -> bool:
    """Let LLVM use 512-bit vectors on an AVX-512 machine; returns whether it will.

    Numba builds one code generator per process, when the first function is decorated, so
    this takes effect only if it runs first; it leaves alone a machine without AVX-512, a
    CPU name or feature list the user set (``NUMBA_CPU_NAME``, ``NUMBA_CPU_FEATURES``), and
    ``DRINSGEN_512_BIT=0`` (for a CPU that lowers its clock on 512-bit instructions, as
    older Xeons do).  Process-wide: other Numba code of the process gets the width too (the
    same numbers for plain IEEE code, perhaps at another speed; ``fastmath`` reductions may
    round differently)."""
    config = numba.core.config
    if config.CPU_FEATURES is not None:
        return "-prefer-256-bit" in config.CPU_FEATURES.split(",")
    if (os.environ.get("DRINSGEN_512_BIT", "1") == "0" or config.CPU_NAME is not None
            or "_toplevel_target_context" in vars(cpu_target)):  # the code generator exists
        return False
    features = get_host_cpu_features()
    if "+avx512f" not in features.split(","):
        return False
    config.CPU_FEATURES = features + ",-prefer-256-bit"
    return True


#: whether our kernels are compiled with 512-bit vectors (see :func:`prefer_512_bit_vectors`)
WIDE_VECTORS = prefer_512_bit_vectors()


_slp_lock = threading.Lock()
_slp_depth = 0  # the threads inside slp_vectorised (and their nesting)
_slp_before = 0  # the setting before the first of them entered


@contextlib.contextmanager
def slp_vectorised():
    """Compile (and call) our kernels with Numba's SLP vectoriser on; restores the setting
    when the last thread inside leaves.  The setting is process-wide: a function that
    another thread compiles meanwhile gets the vectoriser too.  Counted, not saved and
    restored by each caller: the pipeline calls kernels from two threads at once (its
    truth one chunk ahead), and one thread's restore must not switch the vectoriser off
    under a kernel the other is compiling (its cache entry would keep the slow code)."""
    global _slp_depth, _slp_before
    from numba.core import config
    with _slp_lock:
        if _slp_depth == 0:
            _slp_before = config.SLP_VECTORIZE
        _slp_depth += 1
        config.SLP_VECTORIZE = 1
    try:
        yield
    finally:
        with _slp_lock:
            _slp_depth -= 1
            if _slp_depth == 0:
                config.SLP_VECTORIZE = _slp_before


def helper(**options):
    """``@helper()``: a Numba function called from kernels (compiled as part of them)."""
    from numba import njit
    return njit(**HELPER_FLAGS, **options)


def serialised_compilation(dispatcher):
    """Let one process at a time compile (or load) a signature of ``dispatcher``: the others
    wait, then load it from the cache.  Returns the dispatcher.

    Numba's on-disk cache is not safe for processes that compile one function at once (a
    joblib multirun, SLURM jobs on a shared file system, test workers, all starting with an
    empty cache): each reads the function's index, numbers its new entry after the entries
    it read and writes index and entry back, so two processes compiling two signatures can
    both write entry 1, and the index can then name the other signature's machine code
    (numba issues #4807 and #10128, open).  A file lock per kernel, next to its cache
    entries, is taken around :meth:`Dispatcher.compile`, which Numba calls only for a
    signature the process does not have yet; calls with a known signature never touch it.
    The lock file's path is ``dispatcher.compile_lock``.
    Helpers have no cache entries of their own, so that the one index a compilation writes
    is its kernel's, under that kernel's lock (a helper shared by two kernels would
    otherwise be written by two processes holding different locks)."""
    from filelock import FileLock
    cache_dir = getattr(getattr(dispatcher, "_cache", None), "_cache_path", None) \
        or tempfile.gettempdir()
    func = dispatcher.py_func
    lock = FileLock(os.path.join(cache_dir, f"{func.__module__}.{func.__qualname__}.lock"))
    compile_signature = dispatcher.compile

    def compile(sig):
        os.makedirs(cache_dir, exist_ok=True)
        with lock:
            return compile_signature(sig)
    dispatcher.compile = compile
    dispatcher.compile_lock = lock.lock_file
    return dispatcher


def kernel(**options):
    """``@kernel(parallel=True, …)``: a kernel entry point, called from Python.  Compiled
    with :data:`FLAGS`, one process at a time (:func:`serialised_compilation`), and run
    under :func:`slp_vectorised`; ``.dispatcher`` is the Numba dispatcher (for
    ``inspect_asm`` and the like)."""
    from numba import njit

    def wrap(py_func):
        dispatcher = serialised_compilation(njit(**FLAGS, **options)(py_func))

        @functools.wraps(py_func)
        def call(*args):
            with slp_vectorised():
                return dispatcher(*args)
        call.dispatcher = dispatcher
        return call
    return wrap


__all__ = ["WIDE_VECTORS", "slp_vectorised", "helper", "kernel"]
