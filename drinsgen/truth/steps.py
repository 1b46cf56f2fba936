"""Which implementation each stage of the truth runs: the eager references or the compiled
kernels, as one record chosen once for a run (:mod:`drinsgen.implementation`).

Every stage of the truth has a readable reference (numpy or PyTorch: the specification,
the test oracle, the device path) and one compiled CPU kernel (:mod:`drinsgen.kernels`)
tested against it: the standard normals of the noise streams, the error-state propagation
of a chunk, the unmodelled sources' per-step sums, and the strapdown mechanisation.  The
simulators are given one :class:`TruthSteps` and call what it holds; none of them asks
which it is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from .error_state import propagate_compiled, propagate_reference
from .mechanisation import mechanise_compiled, mechanise_eager
from .noise import compiled_normals, reference_normals
from .unmodelled import (attitude_sums_compiled, attitude_sums_reference, flexure_filter_compiled,
                         flexure_filter_reference, flicker_steps_compiled, flicker_steps_reference,
                         sensor_sums_compiled, sensor_sums_reference)


@dataclass(frozen=True)
class TruthSteps:
    """The implementation of each stage of the truth.

    Attributes
    ----------
    backend : str
        ``torch`` (the references) or ``compiled`` (the kernels), as recorded.
    normals : callable
        ``normals(keys, first, out)``: the noise streams' standard normals
        (:func:`~drinsgen.truth.noise.compiled_normals`, :func:`~drinsgen.truth.noise.reference_normals`).
    propagate : callable
        ``propagate(sim, nominal, keep_truth)``: one chunk of the error-state truth
        (:func:`~drinsgen.truth.error_state.propagate_compiled`, …``_reference``).
    sensor_sums, attitude_sums : callable
        The unmodelled sources' per-step sums (:mod:`drinsgen.truth.unmodelled`).
    flicker, flexure : callable
        Their two recursions: the flicker's components on its coarse grid, the wave
        flexure's second-order filter (:mod:`drinsgen.truth.unmodelled`).
    mechanise : callable
        The strapdown recursion (:func:`~drinsgen.truth.mechanisation.mechanise_compiled`,
        :func:`~drinsgen.truth.mechanisation.mechanise_eager`).
    """

    backend: str
    normals: Callable
    propagate: Callable
    sensor_sums: Callable
    attitude_sums: Callable
    flicker: Callable
    flexure: Callable
    mechanise: Callable


#: the eager references
REFERENCE = TruthSteps("torch", reference_normals, propagate_reference, sensor_sums_reference,
                       attitude_sums_reference, flicker_steps_reference, flexure_filter_reference,
                       mechanise_eager)
#: the compiled kernels (CPU only)
COMPILED = TruthSteps("compiled", compiled_normals, propagate_compiled, sensor_sums_compiled,
                      attitude_sums_compiled, flicker_steps_compiled, flexure_filter_compiled,
                      mechanise_compiled)

__all__ = ["TruthSteps", "REFERENCE", "COMPILED"]
