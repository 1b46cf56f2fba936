"""Which implementation of each stage runs: the one door to the compiled kernels.

Every stage (truth, noise, filter, diagnosis, strapdown mechanisation) has a readable eager
reference, in PyTorch or numpy, which is its specification, its test oracle and its device
path, and at most one compiled CPU kernel (:mod:`drinsgen.kernels`) tested against it.
``backend`` chooses between them for a whole run:

* ``compiled``: the Numba kernels (CPU only; the default there);
* ``torch``: the eager references (the default on CUDA);
* ``auto``: ``compiled`` on the CPU, ``torch`` on a GPU.

It is resolved once for a run (:func:`resolve_backend`, called by the configuration),
logged, and stored in every shard's attributes (``backend``); the stages receive the
resolved name (a stage constructed on its own, in a script or a test, resolves ``auto``
with the same function for its device).  The two backends agree to rounding (≈ 10⁻¹²,
tested per stage), not bit for bit, so the backend is part of what defines a dataset; a
compiled run keeps the config hash it had before the key existed (0.4.0 made every dataset
with the kernels), another backend gets its own.  Only the compiled kernels give a
trajectory the same bits in any batch or shard: the eager filter's batched products go to
MKL on the CPU, whose rounding of one matrix depends on where it lies in memory (seen on an
AMD EPYC; ``tests/estimation/test_filter.py`` holds that path to 1e-12 across batch sizes).
"""

from __future__ import annotations

BACKENDS = ("auto", "compiled", "torch")


def resolve_backend(backend: str, device: str = "cpu") -> str:
    """``compiled`` or ``torch`` for ``backend`` (one of :data:`BACKENDS`) on ``device``;
    a clear error for a name it does not know or a compiled backend on a GPU."""
    kind = str(device).split(":")[0]
    if backend not in BACKENDS:
        raise ValueError(f"backend: {backend!r}; allowed: {', '.join(BACKENDS)}")
    if backend == "auto":
        return "compiled" if kind == "cpu" else "torch"
    if backend == "compiled" and kind != "cpu":
        raise ValueError(f"backend: 'compiled' runs on the CPU only, device is {device!r}; "
                         "allowed with a GPU: torch, auto")
    return backend


def describe(backend: str) -> str:
    """One line for the log: the backend and, for the kernels, Numba's version and the
    vector width they were built for."""
    if backend != "compiled":
        import torch
        return f"backend torch (eager PyTorch {torch.__version__})"
    import numba

    from .kernels.compiler import WIDE_VECTORS
    return (f"backend compiled (Numba {numba.__version__}, "
            f"{512 if WIDE_VECTORS else 256}-bit vectors preferred)")


__all__ = ["BACKENDS", "resolve_backend", "describe"]
