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

from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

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


def one_ahead(items: Iterable[T], threads: int, name: str = "ahead") -> Iterator[T]:
    """The items of ``items``, each made in a thread of its own while the caller works on
    the one before.

    The pipeline's truth runs here one chunk ahead of its filters: its eager code
    (PyTorch's and numpy's element-wise calls, one thread each) then runs while the
    caller's kernels hold the cores, instead of between them, where the kernels' pool
    waits for the next parallel loop by spinning (OpenMP's active wait: a millisecond of
    the caller's Python costs two of processor time on two cores).  The items are those
    the generator would have yielded, in its order: it runs in one thread, alone, so what
    it computes does not depend on the timing.  An exception in it is raised in the caller
    at the item it would have been; when the caller stops early (an exception,
    ``close()``), the thread is told to stop, closes the generator and is joined.

    Parameters
    ----------
    items : iterable
        What to make; iterated in the thread only, at most two items ahead of the one the
        caller holds (one handed over, one being made).
    threads : int
        Threads of the compiled kernels called while making an item (≥ 1; the thread's
        own Numba setting, so the caller's kernels keep theirs).
    name : str
        The thread's name (for a profiler and the log).

    Yields
    ------
    The items of ``items``, in order.
    """
    import queue
    import threading

    if threads < 1:
        raise ValueError(f"threads: {threads}; allowed: 1 or more")
    handed = queue.Queue(maxsize=1)
    stop = threading.Event()
    end = object()

    def hand(entry) -> bool:
        while not stop.is_set():
            try:
                handed.put(entry, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def make():
        import numba
        numba.set_num_threads(threads)  # per thread: a new one starts with Numba's default
        try:
            for item in items:
                if not hand((item, None)):
                    return
            hand((end, None))
        except BaseException as ex:  # raised again in the caller's thread
            hand((end, ex))
        finally:
            close = getattr(items, "close", None)
            if close is not None:
                close()

    worker = threading.Thread(target=make, name=name, daemon=True)
    worker.start()
    try:
        while True:
            item, failure = handed.get()
            if item is end:
                if failure is not None:
                    raise failure
                return
            yield item
    finally:
        stop.set()
        worker.join()


__all__ = ["BACKENDS", "resolve_backend", "describe", "kernel_threads", "one_ahead", "set_threads"]
