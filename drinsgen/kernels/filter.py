"""Compiled CPU kernels of the strong tracking filter, one per form of P, a whole chunk of
steps per call: what their callers pass in, the tiling, and what the forms share.

The covariance form's kernel is :func:`~drinsgen.kernels.filter_covariance.run_tiles`
(tested against :meth:`~drinsgen.estimation.covariance_form.CovarianceForm.step`), the
square-root form's :func:`~drinsgen.kernels.filter_sqrt.run_tiles_sqrt` (against
:meth:`~drinsgen.estimation.square_root_form.SquareRootForm.step`), and the helpers both call are in :mod:`.filter_common`; this module
re-exports both entry points (and :func:`householder_lists`), so that its callers need only
it.

The eager PyTorch step (:meth:`~drinsgen.estimation.covariance_form.CovarianceForm.step`, the specification these
kernels are tested against) makes a dozen batched passes over the (B, 30, 30) covariances per
step; at B = 1000 every pass moves megabytes, so that step is bound by memory traffic, not
arithmetic.  The kernels turn the loops
inside out: trajectories are grouped in tiles of :data:`LANES`, a tile's covariances
(30 × 30 × LANES) stay in the core's cache for all n steps of a chunk, and every scalar
operation of the textbook step runs on a whole tile at once, as the lane vectors of
:mod:`drinsgen.kernels.lanes` (16-tuples whose sums stay in registers, packed into SIMD
instructions by the SLP vectoriser, which :mod:`drinsgen.kernels.compiler` switches on for it) or,
for H P⁻, as long contiguous loops over rows of 30 × LANES values (the loop vectoriser).
Tiles run in parallel threads.

It is the same filter as the reference step, term for term, in the y basis of
:mod:`drinsgen.estimation.filter` (y = [d (9), s (9), b₁ (6), b₂ (6)]: navigation differences and
common modes, scaled by 1/√2, and the two systems' biases), and uses the structure of the
joint model there (:func:`drinsgen.estimation.filter_kernel.navigation_blocks` forms the blocks)::

    Φ_y = | A   0   G₁  −G₂ |    A (9, 9): the navigation block, common to both systems
          | 0   A   G₁   G₂ |    (they follow the same nominal motion); G_i (9, 6): how
          | 0   0   I       |    system i's biases drive its navigation errors, / √2

and H is a ±1/√2 selection of one or two states per row.  How each form multiplies with
them is in its module's docstring.

One gain for the batch.  A plain Kalman filter (variant ``kf``) does not fade, so its P_k,
S_k and gain follow the Riccati recursion, in which no observation appears, and Φ_k, H, Q
and R are the batch's (one nominal motion, one model): from a common P₀ every trajectory
has the same covariance at every step.  The covariance kernel then runs the whole filter in
one tile only, records its gain step by step (:class:`~drinsgen.kernels.filter_common.
SharedGain`), and the other tiles propagate and update only their states with it, in the
same operations, so with the same bits (tested); the kernel decides it per chunk
(:func:`~drinsgen.kernels.filter_covariance.covariance_is_shared`).  The fading filters'
P depends on their innovations and is each trajectory's own.

Grouped inputs.  The kernels take the named tuples below (:class:`Transition` or
:class:`SqrtTransition`, :class:`FilterModel`, :class:`FilterState`, :class:`FilterOutputs`)
as they are; Numba passes a tuple of arrays and scalars, of mixed types, into a compiled
function by value, the arrays still viewing the caller's memory.  The parallel loop over the
tiles only hands the tuples and the tile's index on, and each tile unpacks them at its top
and takes its own slices: a write to an array reached through a tuple directly in the body
of a ``prange`` loop is lost (numba issue #5872, open; seen here with Numba 0.68.1, a
two-array tuple written in the loop body stayed zero, and bodies that reached into a tuple
holding an integer beside its arrays did not compile), while a write in a function the
body calls lands, whatever the tuple holds.  The kernel tests, which compare every output and the advanced state
with the reference step, would show a lost write.

Arithmetic and reproducibility.  The multiply-adds of the products are fused (one
rounding for a·b + c, :func:`drinsgen.kernels.lanes.fma`): the inner loops then issue one
instruction per multiply-add, with its load folded in, instead of two.  A fused
multiply-add is specified by IEEE 754 and asked for explicitly, lane by lane, while the
compiler itself never fuses (no ``fastmath``), so lanes never mix and every operation is
correctly rounded in a fixed order: a trajectory's bits do not depend on its tile, its
lane or the batch size (a test checks both dtypes; letting the compiler fuse as it likes
did break this in float32: it fused some lanes and not others).  On a CPU without FMA
instructions the fused operation is computed in software, slowly but with the same bits.
The indices the inner loops read from arrays (column lists, H's states, the tile's
trajectories) are unsigned: Numba wraps a signed index it cannot prove non-negative around,
a few integer instructions per access that cost as much as the arithmetic.  The kernels are
compiled by Numba on first use and cached on disk (``__pycache__``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .filter_covariance import run_tiles
from .filter_sqrt import householder_lists, run_tiles_sqrt
from .lanes import LANES

VARIANT_CODES = {"kf": 0, "stf": 1, "rnstf": 2}


class Transition(NamedTuple):
    """One chunk's Φ_y in the blocks the covariance kernel uses (:func:`drinsgen.estimation.
    filter_kernel.navigation_blocks`): ``A`` (n, 9, 9), ``G`` (n, 9, 30) (its columns are the y states it
    multiplies, G₁ in 18-23 and G₂ in 24-29), and the nonzero columns of their rows, unions
    over the chunk, unsigned: those of row i are ``pat_col[q, pat_ptr[p, i]:pat_ptr[p, i + 1]]``
    (``pat_ptr`` (3, 10), ``pat_col`` (4, 81)), p = 0 for A, whose columns are listed as the
    rows of P_d (q = 0) and of P_s (q = 1, the same + 9); p = 1, q = 2 for G₁; p = 2, q = 3
    for G₂."""

    A: np.ndarray
    G: np.ndarray
    pat_ptr: np.ndarray
    pat_col: np.ndarray


class FilterModel(NamedTuple):
    """What stays fixed over a run, in the filter's dtype unless said: H as two (index,
    value) pairs per row (``h_ia``, ``h_ib`` unsigned, ``h_va``, ``h_vb``), the diagonals
    of R (``r``, m), Q (``q``, 30) and H Q Hᵀ (``hqh``, m), the fading weights Λ² (``w``,
    m), the variance ceiling (``ceiling``, 30), θ's states (``theta_index``, 12, unsigned),
    the unseen bias sums that the fading leaves alone (``unseen``, the k of b₁ₖ + b₂ₖ,
    unsigned), the variant (:data:`VARIANT_CODES`), the forgetting factor ρ and weakening factor β
    (which the entry points cast to the filter's dtype),
    ``one`` and ``zero`` in the filter's dtype (Numba would make a literal float64), and the
    output scales to float64 SI (``theta_scale`` (12,), ``gamma_scale`` (m,),
    ``theta_var_scale`` (12,), float64)."""

    h_ia: np.ndarray
    h_ib: np.ndarray
    h_va: np.ndarray
    h_vb: np.ndarray
    r: np.ndarray
    q: np.ndarray
    hqh: np.ndarray
    w: np.ndarray
    ceiling: np.ndarray
    theta_index: np.ndarray
    unseen: np.ndarray
    variant: int
    forgetting: np.floating
    weakening: np.floating
    one: np.floating
    zero: np.floating
    theta_scale: np.ndarray
    gamma_scale: np.ndarray
    theta_var_scale: np.ndarray


class FilterState(NamedTuple):
    """The lane tiles, advanced in place: ``x`` (tiles, 30, L), ``P`` (tiles, 30, 30, L),
    ``V`` (tiles, m, L)."""

    x: np.ndarray
    P: np.ndarray
    V: np.ndarray


class FilterOutputs(NamedTuple):
    """Written by the kernel, trajectory first (padding lanes included), float64 SI:
    ``theta`` (tiles·L, n, 12), ``gamma`` (…, n, m), ``svar`` (…, n, m) the diagonal of the
    innovation covariance S, ``nis`` (…, n) the normalised innovation squared γᵀ S⁻¹ γ,
    ``fading`` (…, n), ``pvar`` (…, n, 12) if ``keep_pvar`` (else (…, 1, 12)); ``failed``
    and ``resets`` (tiles, L) per lane."""

    theta: np.ndarray
    gamma: np.ndarray
    svar: np.ndarray
    nis: np.ndarray
    fading: np.ndarray
    pvar: np.ndarray
    keep_pvar: bool
    failed: np.ndarray
    resets: np.ndarray


class SqrtTransition(NamedTuple):
    """One chunk's Φ_y for the square-root kernel (:meth:`drinsgen.estimation.filter_kernel.CompiledSquareRoot.transition`):
    ``F`` (n, 18, 30) its navigation rows (the bias rows are the identity), the nonzero
    columns of each row, ascending (unions over the chunk), ``f_col[f_ptr[i]:f_ptr[i + 1]]``,
    where those up to column c end (``f_end`` (18, 30): row i's sum for (Φ U)_ic, U being
    upper triangular, is over ``f_col[f_ptr[i]:f_end[i, c]]``), and the Householder sweep's lists (:func:`householder_lists`): for row i the columns it
    folds into its diagonal, ``hh_col[hh_ptr[i]:hh_ptr[i + 1]]`` (i first; column 30 + k is
    the Q^½ column of state k), and the rows above it that the reflection reaches,
    ``hr_row[hr_ptr[i]:hr_ptr[i + 1]]``; all indices unsigned."""

    F: np.ndarray
    f_ptr: np.ndarray
    f_col: np.ndarray
    f_end: np.ndarray
    hh_ptr: np.ndarray
    hh_col: np.ndarray
    hr_ptr: np.ndarray
    hr_row: np.ndarray


def to_tiles(a: np.ndarray, n_tiles: int) -> np.ndarray:
    """(B, …) → (tiles, …, L), padding the batch with copies of its last trajectory (so the
    padding lanes compute a real trajectory's numbers and can never fail on their own)."""
    B = a.shape[0]
    pad = n_tiles * LANES - B
    if pad:
        a = np.concatenate([a, np.repeat(a[-1:], pad, axis=0)], 0)
    a = a.reshape((n_tiles, LANES) + a.shape[1:])
    return np.ascontiguousarray(np.moveaxis(a, 1, -1))


def from_tiles(a: np.ndarray, B: int) -> np.ndarray:
    """(tiles, …, L) → (B, …)."""
    a = np.moveaxis(a, -1, 1)
    return a.reshape((-1,) + a.shape[2:])[:B]


#: ``LANES`` is the tile width its callers pad a batch to (:mod:`.lanes`'s)
__all__ = ["LANES", "VARIANT_CODES", "Transition", "FilterModel", "FilterState", "FilterOutputs",
           "run_tiles", "to_tiles", "from_tiles", "SqrtTransition", "householder_lists",
           "run_tiles_sqrt"]
