"""Compiled CPU kernel of the per-step noise: Philox4x32-10 and the Box-Muller transform.

Normal number j of a trajectory is a pure function of the trajectory's key and of j (a
counter-based generator, Salmon et al. 2011): pair p = j // 2 is the Box-Muller transform
of the 128 bits that Philox4x32-10 gives for the counter (p mod 2³², p div 2³², s₀, s₁)
under the key (k₀, k₁), where k₀, k₁, s₀, s₁ are the trajectory's four 32-bit words
(:func:`drinsgen.model.streams.noise_key`).  Nothing is carried from one chunk to the next, so
chunks of any length, batches of any size and any number of threads give the same bits.

Philox4x32-10 (Random123's reference, whose known-answer vectors the tests check): ten
rounds of, with the multipliers M₀ = 0xD2511F53, M₁ = 0xCD9E8D57,

    (c₀, c₁, c₂, c₃) ← (hi(M₁c₂) ⊕ c₁ ⊕ k₀,  lo(M₁c₂),  hi(M₀c₀) ⊕ c₃ ⊕ k₁,  lo(M₀c₀)),

the key bumped by the Weyl constants (0x9E3779B9, 0xBB67AE85) between rounds.  The 32-bit
words travel in 64-bit integers, whose product of two of them is exact.

Box-Muller: from the words, two uniforms u = (2m + 1)·2⁻⁵³ with m the top 52 bits of
(c₀c₁) and of (c₂c₃), in (0, 1) and never 0 or 1; z₀ = r cos 2πu₂, z₁ = r sin 2πu₂ with
r = √(−2 ln u₁) are independent standard normals (Box & Muller 1958).  |z| < 8.6.

``ln``, ``cos`` and ``sin`` are those of :mod:`drinsgen.kernels.elementary` (plain IEEE arithmetic,
no library call), so the loops vectorise and every machine gives the same bits; u₁ and u₂
are exact in float64 (2m + 1 < 2⁵³) and 2πu₂ is reduced in turns, exactly.

Agreement with numpy's ``log``, ``sin`` and ``cos`` of the same uniforms: ≤ 4·10⁻¹⁴ in z
(tested).  Cost here: ≈ 3 ns per normal and core, against numpy's Philox4x64 with its
ziggurat at ≈ 12 ns.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from .compiler import helper, kernel  # first: the code generator's settings
from .elementary import cos_sin_turn, ln

_M0, _M1 = np.uint64(0xD2511F53), np.uint64(0xCD9E8D57)
_W0, _W1 = np.uint64(0x9E3779B9), np.uint64(0xBB67AE85)
_LOW32 = np.uint64(0xFFFFFFFF)
_U32, _U12, _U1 = np.uint64(32), np.uint64(12), np.uint64(1)
_TWO_M53 = 1.1102230246251565e-16  # 2⁻⁵³

#: pairs per block: the four passes of a block (Philox, ln, sin/cos, the stores) run over
#: small arrays in cache, each a loop that vectorises on its own
_BLOCK = 64


@helper(inline="always")
def philox4x32_10(c0, c1, c2, c3, k0, k1):
    """Philox4x32-10 of the counter (c₀, c₁, c₂, c₃) under the key (k₀, k₁): four 32-bit
    words in, four out, each held in a uint64."""
    for _ in range(10):
        p0 = _M0 * c0
        p1 = _M1 * c2
        c0, c1, c2, c3 = (p1 >> _U32) ^ c1 ^ k0, p1 & _LOW32, (p0 >> _U32) ^ c3 ^ k1, p0 & _LOW32
        k0 = (k0 + _W0) & _LOW32
        k1 = (k1 + _W1) & _LOW32
    return c0, c1, c2, c3


@helper(inline="always")
def open_unit(hi, lo):
    """u = (2m + 1)·2⁻⁵³ ∈ (0, 1) with m the top 52 bits of the 64-bit word (hi, lo)."""
    return np.float64(((((hi << _U32) | lo) >> _U12) << _U1) | _U1) * _TWO_M53


@helper(inline="always")
def normal_pair(k0, k1, s0, s1, p):
    """Normals 2p and 2p + 1 of the stream with key words (k₀, k₁, s₀, s₁)."""
    x0, x1, x2, x3 = philox4x32_10(p & _LOW32, p >> _U32, s0, s1, k0, k1)
    r = np.sqrt(-2.0 * ln(open_unit(x0, x1)))
    c, s = cos_sin_turn(open_unit(x2, x3))
    return r * c, r * s


@helper()
def fill_normals(k0, k1, s0, s1, first, row):
    """row[t] = normal number first + t of one stream, t = 0 … len(row) − 1."""
    n = row.shape[0]
    if n == 0:
        return
    t = 0
    if first & 1:  # an odd start: the second half of a pair
        row[0] = normal_pair(k0, k1, s0, s1, np.uint64(first >> 1))[1]
        t = 1
    pair0 = np.uint64((first + t) >> 1)
    n_pairs = (n - t) >> 1
    u1 = np.empty(_BLOCK)
    u2 = np.empty(_BLOCK)
    r = np.empty(_BLOCK)
    c = np.empty(_BLOCK)
    s = np.empty(_BLOCK)
    for i0 in range(0, n_pairs, _BLOCK):
        nb = min(_BLOCK, n_pairs - i0)
        base = pair0 + np.uint64(i0)
        for i in range(nb):
            p = base + np.uint64(i)
            x0, x1, x2, x3 = philox4x32_10(p & _LOW32, p >> _U32, s0, s1, k0, k1)
            u1[i] = open_unit(x0, x1)
            u2[i] = open_unit(x2, x3)
        for i in range(nb):
            r[i] = np.sqrt(-2.0 * ln(u1[i]))
        for i in range(nb):
            c[i], s[i] = cos_sin_turn(u2[i])
        dst = row[t + 2 * i0:]
        for i in range(nb):
            dst[2 * i] = r[i] * c[i]
            dst[2 * i + 1] = r[i] * s[i]
    if (n - t) & 1:  # an odd end: the first half of a pair
        row[n - 1] = normal_pair(k0, k1, s0, s1, pair0 + np.uint64(n_pairs))[0]


@kernel(parallel=True, nogil=True)
def standard_normals(keys, first, out):
    """out[b, t] = normal number ``first + t`` of stream b, for keys (B, 4) uint32 (k₀, k₁,
    s₀, s₁) and out (B, N) float64; streams in parallel threads."""
    for b in prange(out.shape[0]):
        fill_normals(np.uint64(keys[b, 0]), np.uint64(keys[b, 1]), np.uint64(keys[b, 2]),
                  np.uint64(keys[b, 3]), first, out[b])


__all__ = ["fill_normals", "standard_normals"]
