"""ln, cos and sin written out in IEEE arithmetic, for the compiled kernels' vectorised loops.

A call of the C library's ``log`` or ``cos`` in a loop keeps Numba's compiler from
vectorising it (one scalar call per element), and its last bit depends on the library.
These are plain multiplies, adds, one division and integer operations on the float's bits,
so a loop over them compiles to SIMD instructions and gives the same bits on every machine.

* :func:`ln`: x = 2ᵉ m with m ∈ [√½, √2) (the exponent and mantissa fields of x, exactly),
  ln x = e ln 2 + ln m, ln m = 2 atanh s = 2s (1 + s²/3 + s⁴/5 + … + s¹⁸/19) with
  s = (m − 1)/(m + 1), |s| ≤ 0.172: the first term left out is below 3·10⁻¹⁷ of the
  result; ln 2 is split into a 32-bit high part (e·ln2_hi exact) and the rest, as fdlibm
  does.  Within 2 units in the last place of numpy's ``log`` (tested).
* :func:`cos_sin_turn`: (cos 2πu, sin 2πu) for an angle u in turns, reduced exactly:
  w = 4u, q = round(w), a = (π/2)(w − q) ∈ [−π/4, π/4]; sin a and cos a are their Taylor
  series to a¹⁵ and a¹⁶ (the terms left out are below 10⁻¹⁶), and the quadrant q mod 4
  swaps and signs them.  Within 10⁻¹⁵ of numpy's ``cos(2π u)`` and ``sin(2π u)`` (tested).
"""

from __future__ import annotations

import numpy as np
from numba.core import types as _types
from numba.extending import intrinsic

from .compiler import helper  # first: the code generator's settings

_LN2_HI = 6.93147180369123816490e-01  # ln 2 to 32 bits: e·_LN2_HI is exact (|e| ≤ 1074)
_LN2_LO = 1.90821492927058770002e-10  # ln 2 − _LN2_HI
_SQRT2 = 1.4142135623730951
_HALF_PI = 1.5707963267948966
_TINY = 2.2250738585072014e-308  # the smallest normal float64
_HUGE = 1.7976931348623157e308
_MANTISSA = np.uint64(0x000FFFFFFFFFFFFF)
_ONE_BITS = np.uint64(0x3FF0000000000000)
_U52 = np.uint64(52)


def _reinterpretation(source, target):
    """An intrinsic that reads the bits of a ``source`` value as a ``target`` value (LLVM's
    bitcast: no conversion, no instruction)."""
    def typer(typingctx, x):
        if x != source:
            return None

        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], context.get_value_type(target))
        return target(x), codegen
    return intrinsic(typer)


#: the 64 bits of a float64, as a uint64
float_bits = _reinterpretation(_types.float64, _types.uint64)
#: the float64 whose 64 bits are a uint64's
bits_float = _reinterpretation(_types.uint64, _types.float64)


@helper()
def ln(x):
    """Natural logarithm of a float64 x in the normal range [2⁻¹⁰²², 2¹⁰²⁴); NaN outside it
    (0, subnormals, negatives, ±inf, NaN), where a caller has a bug to find."""
    bits = float_bits(x)
    e = np.float64(np.int64(bits >> _U52) - 1023)
    m = bits_float((bits & _MANTISSA) | _ONE_BITS)  # ∈ [1, 2)
    high = m > _SQRT2
    m = m * 0.5 if high else m
    e = e + 1.0 if high else e
    s = (m - 1.0) / (m + 1.0)
    z = s * s
    p = 1.0 / 19.0
    p = p * z + 1.0 / 17.0
    p = p * z + 1.0 / 15.0
    p = p * z + 1.0 / 13.0
    p = p * z + 1.0 / 11.0
    p = p * z + 1.0 / 9.0
    p = p * z + 1.0 / 7.0
    p = p * z + 1.0 / 5.0
    p = p * z + 1.0 / 3.0
    ln_m = 2.0 * s + 2.0 * s * (z * p)
    y = e * _LN2_HI + (e * _LN2_LO + ln_m)
    return y if (x >= _TINY and x <= _HUGE) else np.nan


@helper()
def cos_sin_turn(u):
    """(cos 2πu, sin 2πu) for a float64 u ∈ [0, 1] (an angle in turns)."""
    w = 4.0 * u
    q = np.floor(w + 0.5)
    a = (w - q) * _HALF_PI  # w − q ∈ [−½, ½] is exact
    z = a * a
    s = -1.0 / 1307674368000.0
    s = s * z + 1.0 / 6227020800.0
    s = s * z - 1.0 / 39916800.0
    s = s * z + 1.0 / 362880.0
    s = s * z - 1.0 / 5040.0
    s = s * z + 1.0 / 120.0
    s = s * z - 1.0 / 6.0
    sin_a = a + a * (z * s)
    c = 1.0 / 20922789888000.0
    c = c * z - 1.0 / 87178291200.0
    c = c * z + 1.0 / 479001600.0
    c = c * z - 1.0 / 3628800.0
    c = c * z + 1.0 / 40320.0
    c = c * z - 1.0 / 720.0
    c = c * z + 1.0 / 24.0
    c = c * z - 0.5
    cos_a = 1.0 + z * c
    quadrant = np.int64(q) & 3
    odd = (quadrant & 1) == 1
    x = sin_a if odd else cos_a
    y = cos_a if odd else sin_a
    # θ = a + quadrant·π/2: (cos θ, sin θ) = (c, s), (−s, c), (−c, −s), (s, −c)
    x = -x if (quadrant == 1 or quadrant == 2) else x
    y = -y if quadrant >= 2 else y
    return x, y


__all__ = ["ln", "cos_sin_turn"]
