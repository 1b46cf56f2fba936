"""Lane vectors for the compiled kernels: sixteen trajectories' copies of one scalar.

The compiled kernels keep a tile of :data:`LANES` trajectories with the lane as the
innermost array dimension (``P[i, j, l]``), and every scalar operation of a textbook step
runs on all lanes at once.  Written as ``for l in range(LANES)`` loops over arrays, those
operations compile to scalar code: LLVM unrolls the iterations, and cannot pack them into
SIMD instructions because a store to one array might alias a load from another.  Here a
lane vector is a 16-tuple held in registers: ``load`` reads the lanes of one entry, the
arithmetic helpers combine tuples element by element, ``store`` writes them back.  The
superword-level-parallelism (SLP) vectoriser then maps each helper onto SIMD instructions
(one 512-bit register holds 16 float32 or 8 float64 lanes), and accumulators stay in
registers instead of making a round trip through memory per multiply-add.  The helpers
are small functions that LLVM inlines where a kernel calls them, before it vectorises.

The compiler settings these rely on (the SLP vectoriser, 512-bit vectors, the helpers'
flags) are applied by :mod:`drinsgen.kernels.compiler`, the one place that sets them.
"""

from __future__ import annotations

import numpy as np
from numba.core import types as _types
from numba.extending import intrinsic

from .compiler import helper

#: trajectories per tile (the length of a lane vector)
LANES = 16




@intrinsic
def fma(typingctx, a, b, c):
    """a·b + c with one rounding (IEEE 754 fusedMultiplyAdd; LLVM's ``llvm.fma``), for three
    floats of one type.  Asked for explicitly, it is the same operation in every lane,
    vectorised or not (the FMA instruction, or a software routine on a CPU without one);
    the compiler's own contraction of a·b + c (``fastmath``) would fuse some lanes and not
    others."""
    if not (isinstance(a, _types.Float) and a == b and b == c):
        return None

    def codegen(context, builder, signature, args):
        ty = context.get_value_type(signature.return_type)
        f = builder.module.declare_intrinsic("llvm.fma", [ty, ty, ty])
        return builder.call(f, args)
    return a(a, b, c), codegen

@helper()
def splat(s):
    """(s, …, s): one scalar in every lane."""
    return (s, s, s, s, s, s, s, s, s, s, s, s, s, s, s, s)


@helper()
def load(a, i, j):
    """The lanes of a[i, j] (a: (…, …, LANES))."""
    return (a[i, j, 0], a[i, j, 1], a[i, j, 2], a[i, j, 3], a[i, j, 4], a[i, j, 5], a[i, j, 6],
            a[i, j, 7], a[i, j, 8], a[i, j, 9], a[i, j, 10], a[i, j, 11], a[i, j, 12],
            a[i, j, 13], a[i, j, 14], a[i, j, 15])


@helper()
def store(a, i, j, v):
    """a[i, j] = v, lane by lane."""
    a[i, j, 0] = v[0]
    a[i, j, 1] = v[1]
    a[i, j, 2] = v[2]
    a[i, j, 3] = v[3]
    a[i, j, 4] = v[4]
    a[i, j, 5] = v[5]
    a[i, j, 6] = v[6]
    a[i, j, 7] = v[7]
    a[i, j, 8] = v[8]
    a[i, j, 9] = v[9]
    a[i, j, 10] = v[10]
    a[i, j, 11] = v[11]
    a[i, j, 12] = v[12]
    a[i, j, 13] = v[13]
    a[i, j, 14] = v[14]
    a[i, j, 15] = v[15]


@helper()
def load1(a, i):
    """The lanes of a[i] (a: (…, LANES))."""
    return (a[i, 0], a[i, 1], a[i, 2], a[i, 3], a[i, 4], a[i, 5], a[i, 6], a[i, 7], a[i, 8],
            a[i, 9], a[i, 10], a[i, 11], a[i, 12], a[i, 13], a[i, 14], a[i, 15])


@helper()
def store1(a, i, v):
    """a[i] = v, lane by lane."""
    a[i, 0] = v[0]
    a[i, 1] = v[1]
    a[i, 2] = v[2]
    a[i, 3] = v[3]
    a[i, 4] = v[4]
    a[i, 5] = v[5]
    a[i, 6] = v[6]
    a[i, 7] = v[7]
    a[i, 8] = v[8]
    a[i, 9] = v[9]
    a[i, 10] = v[10]
    a[i, 11] = v[11]
    a[i, 12] = v[12]
    a[i, 13] = v[13]
    a[i, 14] = v[14]
    a[i, 15] = v[15]


@helper()
def load0(a):
    """The lanes of a (a: (LANES,))."""
    return (a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], a[11], a[12],
            a[13], a[14], a[15])


@helper()
def tile_rows(tile, batch):
    """(LANES,) the trajectories whose lanes tile ``tile`` of a batch of ``batch`` holds, the
    lanes past the batch's end repeating its last trajectory (the padding of
    :func:`drinsgen.kernels.filter.to_tiles`).  Unsigned, so that indexing with them needs no
    wraparound of negative indices."""
    rows = np.empty(LANES, np.uint64)
    for l in range(LANES):
        rows[l] = min(tile * LANES + l, batch - 1)
    return rows


@helper()
def load_rows(a, rows, i, j):
    """(a[rows[0], i, j], …, a[rows[15], i, j]): one entry of LANES trajectories stored
    trajectory first (a: (B, …, …), rows: (LANES,) their indices)."""
    return (a[rows[0], i, j], a[rows[1], i, j], a[rows[2], i, j], a[rows[3], i, j],
            a[rows[4], i, j], a[rows[5], i, j], a[rows[6], i, j], a[rows[7], i, j],
            a[rows[8], i, j], a[rows[9], i, j], a[rows[10], i, j], a[rows[11], i, j],
            a[rows[12], i, j], a[rows[13], i, j], a[rows[14], i, j], a[rows[15], i, j])


@helper()
def add_scaled(c, s, b):
    """c + s·b for a scalar s (multiply, then add: no fused multiply-add)."""
    return (c[0] + s * b[0], c[1] + s * b[1], c[2] + s * b[2], c[3] + s * b[3], c[4] + s * b[4],
            c[5] + s * b[5], c[6] + s * b[6], c[7] + s * b[7], c[8] + s * b[8], c[9] + s * b[9],
            c[10] + s * b[10], c[11] + s * b[11], c[12] + s * b[12], c[13] + s * b[13],
            c[14] + s * b[14], c[15] + s * b[15])


@helper()
def scaled_sum(sa, a, sb, b):
    """sa·a + sb·b for scalars sa, sb."""
    return (sa * a[0] + sb * b[0], sa * a[1] + sb * b[1], sa * a[2] + sb * b[2],
            sa * a[3] + sb * b[3], sa * a[4] + sb * b[4], sa * a[5] + sb * b[5],
            sa * a[6] + sb * b[6], sa * a[7] + sb * b[7], sa * a[8] + sb * b[8],
            sa * a[9] + sb * b[9], sa * a[10] + sb * b[10], sa * a[11] + sb * b[11],
            sa * a[12] + sb * b[12], sa * a[13] + sb * b[13], sa * a[14] + sb * b[14],
            sa * a[15] + sb * b[15])


@helper()
def add_mul(c, a, b):
    """c + a·b, lane by lane."""
    return (c[0] + a[0] * b[0], c[1] + a[1] * b[1], c[2] + a[2] * b[2], c[3] + a[3] * b[3],
            c[4] + a[4] * b[4], c[5] + a[5] * b[5], c[6] + a[6] * b[6], c[7] + a[7] * b[7],
            c[8] + a[8] * b[8], c[9] + a[9] * b[9], c[10] + a[10] * b[10],
            c[11] + a[11] * b[11], c[12] + a[12] * b[12], c[13] + a[13] * b[13],
            c[14] + a[14] * b[14], c[15] + a[15] * b[15])


@helper()
def sub_mul(c, a, b):
    """c − a·b, lane by lane."""
    return (c[0] - a[0] * b[0], c[1] - a[1] * b[1], c[2] - a[2] * b[2], c[3] - a[3] * b[3],
            c[4] - a[4] * b[4], c[5] - a[5] * b[5], c[6] - a[6] * b[6], c[7] - a[7] * b[7],
            c[8] - a[8] * b[8], c[9] - a[9] * b[9], c[10] - a[10] * b[10],
            c[11] - a[11] * b[11], c[12] - a[12] * b[12], c[13] - a[13] * b[13],
            c[14] - a[14] * b[14], c[15] - a[15] * b[15])


@helper()
def mul(a, b):
    """a·b, lane by lane."""
    return (a[0] * b[0], a[1] * b[1], a[2] * b[2], a[3] * b[3], a[4] * b[4], a[5] * b[5],
            a[6] * b[6], a[7] * b[7], a[8] * b[8], a[9] * b[9], a[10] * b[10], a[11] * b[11],
            a[12] * b[12], a[13] * b[13], a[14] * b[14], a[15] * b[15])


@helper()
def add(a, b):
    """a + b, lane by lane."""
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3], a[4] + b[4], a[5] + b[5],
            a[6] + b[6], a[7] + b[7], a[8] + b[8], a[9] + b[9], a[10] + b[10],
            a[11] + b[11], a[12] + b[12], a[13] + b[13], a[14] + b[14], a[15] + b[15])


@helper()
def sub(a, b):
    """a − b, lane by lane."""
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2], a[3] - b[3], a[4] - b[4], a[5] - b[5],
            a[6] - b[6], a[7] - b[7], a[8] - b[8], a[9] - b[9], a[10] - b[10], a[11] - b[11],
            a[12] - b[12], a[13] - b[13], a[14] - b[14], a[15] - b[15])


@helper()
def fused_add_scaled(c, s, b):
    """c + s·b for a scalar s, fused (one rounding per lane)."""
    return (fma(s, b[0], c[0]), fma(s, b[1], c[1]), fma(s, b[2], c[2]), fma(s, b[3], c[3]),
            fma(s, b[4], c[4]), fma(s, b[5], c[5]), fma(s, b[6], c[6]), fma(s, b[7], c[7]),
            fma(s, b[8], c[8]), fma(s, b[9], c[9]), fma(s, b[10], c[10]), fma(s, b[11], c[11]),
            fma(s, b[12], c[12]), fma(s, b[13], c[13]), fma(s, b[14], c[14]),
            fma(s, b[15], c[15]))


@helper()
def fused_add_mul(c, a, b):
    """c + a·b, fused, lane by lane."""
    return (fma(a[0], b[0], c[0]), fma(a[1], b[1], c[1]), fma(a[2], b[2], c[2]),
            fma(a[3], b[3], c[3]), fma(a[4], b[4], c[4]), fma(a[5], b[5], c[5]),
            fma(a[6], b[6], c[6]), fma(a[7], b[7], c[7]), fma(a[8], b[8], c[8]),
            fma(a[9], b[9], c[9]), fma(a[10], b[10], c[10]), fma(a[11], b[11], c[11]),
            fma(a[12], b[12], c[12]), fma(a[13], b[13], c[13]), fma(a[14], b[14], c[14]),
            fma(a[15], b[15], c[15]))


@helper()
def fused_sub_mul(c, a, b):
    """c − a·b, fused, lane by lane."""
    return (fma(-a[0], b[0], c[0]), fma(-a[1], b[1], c[1]), fma(-a[2], b[2], c[2]),
            fma(-a[3], b[3], c[3]), fma(-a[4], b[4], c[4]), fma(-a[5], b[5], c[5]),
            fma(-a[6], b[6], c[6]), fma(-a[7], b[7], c[7]), fma(-a[8], b[8], c[8]),
            fma(-a[9], b[9], c[9]), fma(-a[10], b[10], c[10]), fma(-a[11], b[11], c[11]),
            fma(-a[12], b[12], c[12]), fma(-a[13], b[13], c[13]), fma(-a[14], b[14], c[14]),
            fma(-a[15], b[15], c[15]))


@helper()
def fused_scaled_sum(sa, a, sb, b):
    """sa·a + sb·b for scalars sa, sb: sb·b rounded, then fused with sa·a."""
    return (fma(sa, a[0], sb * b[0]), fma(sa, a[1], sb * b[1]), fma(sa, a[2], sb * b[2]),
            fma(sa, a[3], sb * b[3]), fma(sa, a[4], sb * b[4]), fma(sa, a[5], sb * b[5]),
            fma(sa, a[6], sb * b[6]), fma(sa, a[7], sb * b[7]), fma(sa, a[8], sb * b[8]),
            fma(sa, a[9], sb * b[9]), fma(sa, a[10], sb * b[10]), fma(sa, a[11], sb * b[11]),
            fma(sa, a[12], sb * b[12]), fma(sa, a[13], sb * b[13]), fma(sa, a[14], sb * b[14]),
            fma(sa, a[15], sb * b[15]))


@helper()
def scale(s, a):
    """s·a for a scalar s."""
    return (s * a[0], s * a[1], s * a[2], s * a[3], s * a[4], s * a[5], s * a[6], s * a[7],
            s * a[8], s * a[9], s * a[10], s * a[11], s * a[12], s * a[13], s * a[14],
            s * a[15])


@helper()
def div(a, b):
    """a / b, lane by lane."""
    return (a[0] / b[0], a[1] / b[1], a[2] / b[2], a[3] / b[3], a[4] / b[4], a[5] / b[5],
            a[6] / b[6], a[7] / b[7], a[8] / b[8], a[9] / b[9], a[10] / b[10], a[11] / b[11],
            a[12] / b[12], a[13] / b[13], a[14] / b[14], a[15] / b[15])


@helper()
def sqrt(a):
    """√a, lane by lane (correctly rounded, as the scalar square root)."""
    return (np.sqrt(a[0]), np.sqrt(a[1]), np.sqrt(a[2]), np.sqrt(a[3]), np.sqrt(a[4]),
            np.sqrt(a[5]), np.sqrt(a[6]), np.sqrt(a[7]), np.sqrt(a[8]), np.sqrt(a[9]),
            np.sqrt(a[10]), np.sqrt(a[11]), np.sqrt(a[12]), np.sqrt(a[13]), np.sqrt(a[14]),
            np.sqrt(a[15]))


@helper()
def at_least(a, s):
    """a where a > s, else the scalar s (NaN gives s)."""
    return (a[0] if a[0] > s else s, a[1] if a[1] > s else s, a[2] if a[2] > s else s,
            a[3] if a[3] > s else s, a[4] if a[4] > s else s, a[5] if a[5] > s else s,
            a[6] if a[6] > s else s, a[7] if a[7] > s else s, a[8] if a[8] > s else s,
            a[9] if a[9] > s else s, a[10] if a[10] > s else s, a[11] if a[11] > s else s,
            a[12] if a[12] > s else s, a[13] if a[13] > s else s, a[14] if a[14] > s else s,
            a[15] if a[15] > s else s)


@helper()
def positive_or(a, s):
    """a where a > 0, else the scalar s (NaN gives s)."""
    return (a[0] if a[0] > 0 else s, a[1] if a[1] > 0 else s, a[2] if a[2] > 0 else s,
            a[3] if a[3] > 0 else s, a[4] if a[4] > 0 else s, a[5] if a[5] > 0 else s,
            a[6] if a[6] > 0 else s, a[7] if a[7] > 0 else s, a[8] if a[8] > 0 else s,
            a[9] if a[9] > 0 else s, a[10] if a[10] > 0 else s, a[11] if a[11] > 0 else s,
            a[12] if a[12] > 0 else s, a[13] if a[13] > 0 else s, a[14] if a[14] > 0 else s,
            a[15] if a[15] > 0 else s)


@helper()
def where_positive(c, a, b):
    """a where c > 0, else b, lane by lane (NaN in c gives b)."""
    return (a[0] if c[0] > 0 else b[0], a[1] if c[1] > 0 else b[1], a[2] if c[2] > 0 else b[2],
            a[3] if c[3] > 0 else b[3], a[4] if c[4] > 0 else b[4], a[5] if c[5] > 0 else b[5],
            a[6] if c[6] > 0 else b[6], a[7] if c[7] > 0 else b[7], a[8] if c[8] > 0 else b[8],
            a[9] if c[9] > 0 else b[9], a[10] if c[10] > 0 else b[10],
            a[11] if c[11] > 0 else b[11], a[12] if c[12] > 0 else b[12],
            a[13] if c[13] > 0 else b[13], a[14] if c[14] > 0 else b[14],
            a[15] if c[15] > 0 else b[15])


__all__ = ["LANES", "fma", "splat", "load", "store", "load1", "store1", "load0", "tile_rows",
           "load_rows", "add_scaled", "scaled_sum", "add_mul", "sub_mul", "mul", "add", "sub",
           "fused_add_scaled", "fused_add_mul", "fused_sub_mul", "fused_scaled_sum", "scale", "div",
           "sqrt", "at_least", "positive_or", "where_positive"]
