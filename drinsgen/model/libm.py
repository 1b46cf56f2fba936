"""exp, log and a geometric grid as the C library computes them, one number at a time.

On a CPU with AVX-512 (numpy's ``X86_V4``) numpy takes SIMD code of its own for float64
``exp``, ``log``, ``log10`` and ``power``, which rounds some results differently from the C
library (1 831 of 60 000 exponentials, 5 of the 61 levels of a ``geomspace`` from 0.1 to 100,
measured on an AMD EPYC with AVX-512, numpy 2.4); on every other x86 CPU numpy calls the C
library for them. A number that reaches a dataset must not depend on the CPU (the shipped
manifests are checked bit for bit), so what the model computes with these functions, it
takes from here: the C library's results, the same numbers numpy gives on an AVX2 CPU.
glibc's ``exp``, ``log`` and ``pow`` are the same on every x86 CPU (they take no SIMD
path of their own), and ``sqrt``, ``sin`` and ``cos`` need no such care: sqrt is exactly
rounded everywhere and numpy's float64 sine and cosine call the C library on every CPU.

Only for small arrays (the model's constants, a chunk's few thousand times): one call of the
C library per element, about 0.1 µs.
"""

from __future__ import annotations

import math

import numpy as np

_exp = np.frompyfunc(math.exp, 1, 1)
_log = np.frompyfunc(math.log, 1, 1)


def exp(x) -> np.ndarray:
    """e^x, element by element.

    Parameters
    ----------
    x : float or array-like of float
        The exponents.

    Returns
    -------
    float64 array of x's shape (0-d for a number).
    """
    return np.asarray(_exp(np.asarray(x, dtype=np.float64)), dtype=np.float64)


def log(x) -> np.ndarray:
    """ln x, element by element.

    Parameters
    ----------
    x : float or array-like of float
        Positive numbers.

    Returns
    -------
    float64 array of x's shape (0-d for a number).
    """
    return np.asarray(_log(np.asarray(x, dtype=np.float64)), dtype=np.float64)


def geomspace(start: float, stop: float, num: int) -> np.ndarray:
    """``num`` numbers from ``start`` to ``stop`` (both > 0, both included) in geometric
    progression: 10^y at y evenly spaced from log₁₀ start to log₁₀ stop, the ends exactly
    ``start`` and ``stop`` (numpy's ``geomspace``, with the C library's log₁₀ and pow).

    Parameters
    ----------
    start, stop : float
        The first and last numbers (> 0).
    num : int
        How many (≥ 2).

    Returns
    -------
    (num,) float64
    """
    y = np.linspace(math.log10(start), math.log10(stop), num)
    out = np.array([10.0 ** v for v in y.tolist()])
    out[0], out[-1] = start, stop
    return out


__all__ = ["exp", "log", "geomspace"]
