"""Which implementation of each stage runs: the one door to the compiled kernels.

Every stage (truth, noise, filter, diagnosis, the GLR and CUSUM tests, strapdown
mechanisation, the nominal model's Φ_k) has a readable eager reference, in PyTorch or numpy,
which is its specification, its test oracle and its device path, and at most one compiled
CPU kernel (:mod:`drinsgen.kernels`) tested against it.  ``backend`` chooses between them for a whole run:

* ``compiled``: the Numba kernels (CPU only; the default there);
* ``torch``: the eager references (the default on CUDA);
* ``auto``: ``compiled`` on the CPU, ``torch`` on a GPU.

It is resolved once for a run (:func:`resolve_backend`, called by
:func:`drinsgen.implementation.implementation` for the configuration), logged, and stored
in every shard's attributes (``backend``); the stages receive the implementations it
selects, never the name (a stage built on its own, in a script or a test, is given them
the same way).  The threads follow the backend too
(:func:`set_threads`).  The two backends agree to rounding (≈ 10⁻¹²,
tested per stage), not bit for bit, so the backend is part of what defines a dataset; a
compiled run keeps the config hash it had before the key existed (0.4.0 made every dataset
with the kernels), another backend gets its own.  Only the compiled kernels give a
trajectory the same bits in any batch or shard: the eager filter's batched products go to
MKL on the CPU, whose rounding of one matrix depends on where it lies in memory (seen on an
AMD EPYC; ``tests/estimation/test_filter.py`` holds that path to 1e-12 across batch sizes).
"""

from __future__ import annotations

BACKENDS = ("auto", "compiled", "torch")

#: threads of the compiled kernels' pool, set by :func:`set_threads` (None: PyTorch's count)
_kernel_threads: int | None = None


def resolve_backend(backend: str, device: str = "cpu") -> str:
    """``compiled`` or ``torch`` for ``backend`` (one of :data:`BACKENDS`) on ``device``;
    a clear error for a name it does not know or a compiled backend on a GPU.

    Parameters
    ----------
    backend : {"auto", "compiled", "torch"}
        The configured backend; ``auto`` is ``compiled`` on the CPU and ``torch`` elsewhere.
    device : str
        The run's device (``"cpu"``, ``"cuda"``, ``"cuda:1"``, ...); only its kind counts.

    Returns
    -------
    {"compiled", "torch"}
    """
    kind = str(device).split(":")[0]
    if backend not in BACKENDS:
        raise ValueError(f"backend: {backend!r}; allowed: {', '.join(BACKENDS)}")
    if backend == "auto":
        return "compiled" if kind == "cpu" else "torch"
    if backend == "compiled" and kind != "cpu":
        raise ValueError(f"backend: 'compiled' runs on the CPU only, device is {device!r}; "
                         "allowed with a GPU: torch, auto")
    return backend


def set_threads(threads: int, backend: str) -> tuple[int, int]:
    """The thread policy of a run: ``threads`` (≥ 1, the job's share of the cores) for the
    compiled kernels, one for eager PyTorch where the kernels do the work.

    With ``backend="compiled"`` PyTorch only forms the ship's motion, the nominal model's A
    and step-mean C_s^n and the unmodelled sources' inputs: element-wise operations on a few
    thousand to 3·10⁴ numbers, each an OpenMP parallel region that ends in a barrier.  When
    another process holds a core, every barrier waits for a thread the scheduler has parked,
    and the run collapsed (``benchmark=realistic split=val size=mini`` beside other work:
    346–422 s with two PyTorch threads, 70–148 s with one, docs/performance.md).  The
    kernels' parallel loops are coarse (a tile of 16 trajectories for a whole chunk), so a
    parked thread costs them at most its share.  One PyTorch thread is also the setting the shipped manifests
    were made with (``threads=1``), so ``threads`` no longer reaches the bits: with more,
    ATen splits an element-wise pass at a point that depends on the array's length, and the
    remainders of its vector loops (scalar code, which may round a sine differently) fall
    elsewhere.  With ``backend="torch"`` (the eager references, dense batched products)
    PyTorch gets ``threads``.

    Parameters
    ----------
    threads : int
        Threads for the run (≥ 1).
    backend : {"compiled", "torch"}
        The resolved backend (:func:`resolve_backend`).

    Returns
    -------
    (torch_threads, kernel_threads) : tuple of int
        What was set: ``torch.set_num_threads`` and the kernels' pool (capped at Numba's
        ``NUMBA_NUM_THREADS``).
    """
    global _kernel_threads
    import numba
    import torch
    if threads < 1:
        raise ValueError(f"threads: {threads}; allowed: 1 or more (0 is resolved before)")
    kernels = min(threads, numba.config.NUMBA_NUM_THREADS)
    torch_threads = 1 if backend == "compiled" else threads
    torch.set_num_threads(torch_threads)
    numba.set_num_threads(kernels)
    _kernel_threads = kernels
    return torch_threads, kernels


def kernel_threads() -> int:
    """Threads for a compiled kernel's parallel loop: those of :func:`set_threads`, or,
    where it was not called (a script, a test), PyTorch's thread count."""
    import numba
    import torch
    n = _kernel_threads if _kernel_threads is not None else torch.get_num_threads()
    return max(1, min(n, numba.config.NUMBA_NUM_THREADS))


def describe(backend: str) -> str:
    """One line for the log: the backend and, for the kernels, Numba's version and the
    vector width they were built for.

    Parameters
    ----------
    backend : {"compiled", "torch"}
        The resolved backend (:func:`resolve_backend`).
    """
    if backend != "compiled":
        import torch
        return f"backend torch (eager PyTorch {torch.__version__})"
    import numba

    from .kernels.compiler import WIDE_VECTORS
    return (f"backend compiled (Numba {numba.__version__}, "
            f"{512 if WIDE_VECTORS else 256}-bit vectors preferred)")


__all__ = ["BACKENDS", "resolve_backend", "describe"]
