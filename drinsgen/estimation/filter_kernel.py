"""The door from the filter to its compiled kernels (:mod:`drinsgen.kernels.filter`).

:class:`CompiledCovariance` and :class:`CompiledSquareRoot` are the covariance and
square-root forms (:mod:`.covariance_form`, :mod:`.square_root_form`) with the chunk loop
done by the kernel: they form the blocks of Φ_y the kernel uses, its constants once, and
keep the state in the kernel's lane tiles from chunk to chunk (converted back whenever it
is read).  The eager forms are their specification: the tests hold each to its form's
reference to rounding.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ..backend import kernel_threads
from .covariance_form import CovarianceForm
from .filter import N_NAV2
from .forms import FilterOutput
from .square_root_form import SquareRootForm


#: the blocks last formed, per filter scaling and dtype: (Φ, its blocks).  Every filter of a
#: pass (``rnstf`` and the detectors' ``kf`` and ``stf``) filters the same chunk, whose Φ is
#: made once and never changed (:class:`~drinsgen.model.nominal.NominalChunk`), so the first
#: forms them and the others reuse them.  Holding Φ keeps its identity from being reused.
_LAST_BLOCKS: dict = {}


def navigation_blocks(filt, phi_si: torch.Tensor):
    """The blocks of Φ_y that the compiled kernel uses, formed from Φ's blocks directly.

    With Φ = blkdiag(Φ₁, Φ₂), Φ_i = [[A, B_i], [0, I]] and A common to both systems (they
    follow the same nominal motion)::

        Φ_y = | A   0   G₁  −G₂ |    in the scaled y basis: A ← D⁻¹ A D,
              | 0   A   G₁   G₂ |    G_i = D⁻¹ B_i D / √2
              | 0   0   I       |

    exactly: A₊ = A and A₋ = 0, where T Φ Tᵀ would leave rounding in both.  Formed once for
    each Φ tensor (the filters of a pass share them; :data:`_LAST_BLOCKS`): they are read,
    never written.

    Parameters
    ----------
    filt : StrongTrackingFilter
        The filter (its scaling D and dtype).
    phi_si : (n, 30, 30) float64
        Φ_k in SI.

    Returns
    -------
    A (n, 9, 9) and G (n, 9, 30) (G₁ in columns 18-23, G₂ in 24-29: indexed by the y state
    it multiplies, as P's rows are) in the filter's dtype, and the nonzero columns of the
    rows of A, G₁ and G₂ (unions over the chunk) as unsigned pointers (3, 10) into unsigned
    column lists (4, 81): A's columns for P_d (list 0) and P_s (list 1, the same + 9), G₁'s
    (2), G₂'s (3).  Unsigned, because Numba wraps around a signed index it cannot prove
    non-negative, a fix-up per access that made the inner loops as many integer
    instructions as arithmetic.  Raises if Φ lacks the structure (the joint model always
    has it; a Φ from elsewhere may not).
    """
    key = (filt.d.cpu().numpy().tobytes(), filt.dtype)
    last = _LAST_BLOCKS.get(key)
    if last is not None and last[0] is phi_si:
        return last[1]
    blocks = _form_blocks(filt, phi_si)
    _LAST_BLOCKS[key] = (phi_si, blocks)
    return blocks


def _form_blocks(filt, phi_si: torch.Tensor):
    """:func:`navigation_blocks`, formed."""
    phi = phi_si.to(torch.float64).cpu().numpy()
    n = phi.shape[0]
    a, b1, b2 = phi[:, :9, :9], phi[:, :9, 9:15], phi[:, 15:24, 24:30]
    expected = np.zeros_like(phi)
    expected[:, :9, :9] = expected[:, 15:24, 15:24] = a
    expected[:, :9, 9:15], expected[:, 15:24, 24:30] = b1, b2
    expected[:, 9:15, 9:15] = expected[:, 24:, 24:] = np.eye(6)
    if not np.array_equal(phi, expected):
        raise ValueError("the compiled filter needs Φ = blkdiag(Φ₁, Φ₂) with constant biases "
                         "and a navigation block common to both systems; use "
                         "backend='torch'")
    d = filt.d.cpu().numpy()
    d_nav, d_bias = d[:9], d[9:15]
    a_s = a * d_nav / d_nav[:, None]
    g = np.zeros((n, 9, 30))
    g[..., N_NAV2:N_NAV2 + 6] = b1 * d_bias / d_nav[:, None] / math.sqrt(2.0)
    g[..., N_NAV2 + 6:] = b2 * d_bias / d_nav[:, None] / math.sqrt(2.0)
    ptr = np.zeros((3, 10), np.uint64)
    col = np.zeros((4, 81), np.uint64)
    for p, block in enumerate((a_s, g[..., N_NAV2:N_NAV2 + 6], g[..., N_NAV2 + 6:])):
        nonzero = (block != 0).any(0)  # (9, columns), union over the chunk
        ptr[p, 1:] = np.cumsum(nonzero.sum(1))
        cols = np.nonzero(nonzero)[1] + (0, N_NAV2, N_NAV2 + 6)[p]
        col[(0, 2, 3)[p], :len(cols)] = cols
    col[1] = col[0] + 9  # the common modes' columns
    np_dtype = np.float64 if filt.dtype == torch.float64 else np.float32
    return a_s.astype(np_dtype), g.astype(np_dtype), ptr, col


class _Compiled:
    """What both compiled forms add to their eager form: the kernel's constants, the lane
    tiles that hold the state between chunks, and the call."""

    backend = "compiled"

    def __init__(self, filt, p0, batch):
        super().__init__(filt, p0, batch)
        self.tiles = None  # the kernel's (x, C, V) in lane tiles, between chunks
        self.model = None  # the kernel's constants (made on its first call)

    def release(self) -> None:
        if self.tiles is not None:
            from ..kernels.filter import from_tiles
            B = self.filter.variance_resets.shape[0]
            self._x, self._C, self._V = (torch.from_numpy(from_tiles(a, B).copy()) for a in self.tiles)
            self.tiles = None

    def kernel_model(self, np_dtype):
        """The kernel's :class:`~drinsgen.kernels.filter.FilterModel` (made once)."""
        if self.model is None:
            from ..kernels import filter as fk
            f = self.filter
            vec = lambda t: np.ascontiguousarray(t.cpu().numpy().astype(np_dtype))  # noqa: E731
            s, m = f.settings, len(f.obs_rows)
            self.model = fk.FilterModel(
                h_ia=f.h_ia.numpy().astype(np.uint64), h_ib=f.h_ib.numpy().astype(np.uint64),
                h_va=vec(f.h_va), h_vb=vec(f.h_vb), r=vec(f.r), q=vec(f.q_diag),
                hqh=vec(f.hqh), w=vec(f.w) if f.w is not None else np.ones(m, np_dtype),
                ceiling=vec(f.ceiling), theta_index=f.theta_index.numpy().astype(np.uint64),
                unseen=np.array(f.unseen, np.uint64),
                variant=fk.VARIANT_CODES[s.variant], forgetting=np_dtype(s.forgetting),
                weakening=np_dtype(s.weakening), one=np_dtype(1.0), zero=np_dtype(0.0),
                theta_scale=f.theta_scale.numpy(), gamma_scale=f.dz.numpy(),
                theta_var_scale=(f.theta_scale ** 2).numpy())
        return self.model

    def transition(self, phi_si):
        """The chunk's transition for this form's kernel and its numpy dtype."""
        raise NotImplementedError

    def call(self, tr, model, z, state, first, out):
        """One call of this form's kernel over the chunk."""
        raise NotImplementedError

    def run(self, phi_si, z, keep_theta_var) -> FilterOutput:
        """The chunk in one call of the compiled kernel (state converted to lane tiles).

        Parameters and returns as :meth:`~drinsgen.estimation.forms.FilterForm.run`.
        """
        import numba

        from ..kernels import filter as fk
        filt = self.filter
        tr, np_dtype = self.transition(phi_si)
        B, n, m = z.shape
        tiles = -(-B // fk.LANES)
        first = self.tiles is None and self._V is None
        if self.tiles is None:
            V = np.zeros((B, m), np_dtype) if self._V is None else self._V.numpy()
            self.tiles = fk.FilterState(*(fk.to_tiles(a, tiles)
                                          for a in (self._x.numpy(), self._C.numpy(), V)))
        zt = np.ascontiguousarray(z.numpy())  # read trajectory first, as the outputs are written
        # the outputs, trajectory first, padding lanes included (sliced off below: no copy),
        # written by the kernel in float64 SI (what outputs_si makes of the eager forms')
        pad = tiles * fk.LANES
        out = fk.FilterOutputs(theta=np.empty((pad, n, 12)), gamma=np.empty((pad, n, m)),
                               svar=np.empty((pad, n, m)), nis=np.empty((pad, n)),
                               fading=np.empty((pad, n)),
                               pvar=np.empty((pad, n if keep_theta_var else 1, 12)),
                               keep_pvar=keep_theta_var, failed=np.zeros((tiles, fk.LANES), np.int8),
                               resets=np.zeros((tiles, fk.LANES), np.int64))
        numba.set_num_threads(kernel_threads())
        self.call(tr, self.kernel_model(np_dtype), zt, self.tiles, first, out)
        filt.variance_resets += torch.from_numpy(fk.from_tiles(out.resets, B).copy())
        if bool(fk.from_tiles(out.failed, B).any()):
            raise FloatingPointError("innovation covariance S lost positive definiteness")
        t = lambda arr: torch.from_numpy(arr[:B])  # noqa: E731
        return FilterOutput(t(out.theta), t(out.gamma), t(out.fading),
                            t(out.pvar) if keep_theta_var else None, t(out.svar), t(out.nis))


class CompiledCovariance(_Compiled, CovarianceForm):
    """The covariance form, its chunk loop in :func:`drinsgen.kernels.filter.run_tiles`."""

    def transition(self, phi_si):
        """The blocks of Φ_y the covariance kernel uses (:func:`navigation_blocks`), as a
        :class:`~drinsgen.kernels.filter.Transition`.

        Parameters
        ----------
        phi_si : (n, 30, 30) float64
            Φ_k in SI.

        Returns
        -------
        (Transition, numpy dtype): the transition and the filter's numpy dtype.
        """
        from ..kernels import filter as fk
        tr = fk.Transition(*navigation_blocks(self.filter, phi_si))
        return tr, tr.A.dtype.type

    def call(self, tr, model, z, state, first, out):
        """One call of :func:`drinsgen.kernels.filter.run_tiles` over the chunk.

        Parameters
        ----------
        tr : Transition
            The chunk's transition (:meth:`transition`).
        model : FilterModel
            The kernel's constants (:meth:`kernel_model`).
        z : (B, n, m) ndarray
            The scaled observations in the filter's dtype, C-contiguous.
        state : FilterState
            x, C and V in lane tiles, advanced in place.
        first : bool
            Whether the chunk's first step is the filter's first (V starts from γγᵀ, eq. 14).
        out : FilterOutputs
            The per-step outputs, written in float64 SI.
        """
        from ..kernels import filter as fk
        fk.run_tiles(tr, model, z, state, first, out)


# the unseen bias sums' recursion of a compiled run runs in the compiled covariance form
CompiledCovariance.covariance_form = CompiledCovariance


class CompiledSquareRoot(_Compiled, SquareRootForm):
    """The square-root form, its chunk loop in :func:`drinsgen.kernels.filter.run_tiles_sqrt`.

    Parameters
    ----------
    filt : StrongTrackingFilter
        The filter whose model the steps use.
    p0 : (30, 30) float64
        P₀ in the filter's scaled y basis.
    batch : int
        B, the trajectories filtered at once.
    """

    covariance_form = CompiledCovariance

    def __init__(self, filt, p0, batch):
        super().__init__(filt, p0, batch)
        self.sweep_key = self.sweep = None  # the Householder lists of the last Φ pattern

    def transition(self, phi_si):
        """Φ_y for the square-root kernel: its navigation rows (n, 18, 30), formed from the
        blocks of :func:`navigation_blocks` (so both forms filter with the same numbers),
        their nonzero columns (unions over the chunk) and the Householder sweep's lists for
        that pattern (:func:`drinsgen.kernels.filter.householder_lists`, found once per
        pattern), as a :class:`~drinsgen.kernels.filter.SqrtTransition`.

        Parameters
        ----------
        phi_si : (n, 30, 30) float64
            Φ_k in SI.

        Returns
        -------
        (SqrtTransition, numpy dtype): the transition and the filter's numpy dtype.
        """
        from ..kernels import filter as fk
        filt = self.filter
        a, g, _, _ = navigation_blocks(filt, phi_si)
        n = a.shape[0]
        f = np.zeros((n, N_NAV2, 30), a.dtype)
        f[:, :9, :9] = f[:, 9:, 9:18] = a
        f[:, :, N_NAV2:N_NAV2 + 6] = np.concatenate([g[..., N_NAV2:N_NAV2 + 6]] * 2, 1)
        f[:, :9, N_NAV2 + 6:] = -g[..., N_NAV2 + 6:]
        f[:, 9:, N_NAV2 + 6:] = g[..., N_NAV2 + 6:]
        nonzero = (f != 0).any(0)
        key = nonzero.tobytes()
        if self.sweep_key != key:
            driven = np.nonzero(filt.q_diag.cpu().numpy() > 0)[0]
            self.sweep_key, self.sweep = key, fk.householder_lists(nonzero, driven, filt.unseen)
        f_ptr = np.cumsum([0] + list(nonzero.sum(1))).astype(np.uint64)
        f_col = np.nonzero(nonzero)[1].astype(np.uint64)
        f_end = (f_ptr[:-1, None] + np.cumsum(nonzero, 1)).astype(np.uint64)  # (18, 30)
        tr = fk.SqrtTransition(np.ascontiguousarray(f), f_ptr, f_col, f_end, *self.sweep)
        return tr, tr.F.dtype.type

    def call(self, tr, model, z, state, first, out):
        """One call of :func:`drinsgen.kernels.filter.run_tiles_sqrt` over the chunk (with
        the driven states and Q^½'s diagonal).

        Parameters as :meth:`CompiledCovariance.call` (``tr`` a SqrtTransition).
        """
        from ..kernels import filter as fk
        filt = self.filter
        np_dtype = tr.F.dtype.type
        driven = torch.nonzero(filt.q_diag > 0).flatten()
        fk.run_tiles_sqrt(tr, model, driven.numpy().astype(np.uint64),
                          filt.q_diag.sqrt().numpy().astype(np_dtype), z, state, first, out)


__all__ = ["navigation_blocks", "CompiledCovariance", "CompiledSquareRoot"]
