"""What each stage runs, chosen once for a run: ``backend`` × ``filter.form`` resolved into
the implementations the stages are given.

Every stage has a readable eager reference (its specification, test oracle and device
path) and at most one compiled CPU kernel tested against it (:mod:`drinsgen.backend`); the
filter has two forms of P besides (covariance, square root).  The configuration resolves
``backend`` (``auto``: the kernels on the CPU, the references on a GPU) and ``filter.form``
(``auto``: the square-root form in float32, the covariance form in float64) here, once,
into an :class:`Implementation`; the stages receive what it holds and never ask again
(``tests/test_architecture.py`` keeps it so).  The names are logged and recorded in every
shard (``backend``, ``filter_form``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from .backend import resolve_backend
from .detection.cusum import page_compiled, page_reference
from .estimation.covariance_form import CovarianceForm
from .estimation.diagnosis import update_compiled, update_reference
from .estimation.filter import FORMS
from .estimation.filter_kernel import CompiledCovariance, CompiledSquareRoot
from .estimation.forms import FilterForm
from .estimation.glr import COMPILED as GLR_COMPILED
from .estimation.glr import REFERENCE as GLR_REFERENCE
from .estimation.glr import GlrSteps
from .estimation.square_root_form import SquareRootForm
from .estimation.transition import joint_transitions_compiled
from .model.error_model import joint_transitions
from .truth.steps import COMPILED, REFERENCE, TruthSteps

#: (backend, form) → the filter's form type
FILTER_FORMS = {("torch", "covariance"): CovarianceForm, ("torch", "square_root"): SquareRootForm,
                ("compiled", "covariance"): CompiledCovariance,
                ("compiled", "square_root"): CompiledSquareRoot}


@dataclass(frozen=True)
class Implementation:
    """The implementation of every stage of a run.

    Attributes
    ----------
    backend : str
        ``compiled`` or ``torch``, resolved.
    form : str
        ``covariance`` or ``square_root``, resolved.
    truth : TruthSteps
        The truth's stages (:mod:`drinsgen.truth.steps`).
    filter : type of FilterForm
        The filter's form (:mod:`drinsgen.estimation.forms`).
    diagnosis : callable
        The modified-Bayes test's update (:func:`~drinsgen.estimation.diagnosis.update_compiled`
        or :func:`~drinsgen.estimation.diagnosis.update_reference`).
    glr : GlrSteps
        The GLR test's gains and bank (:data:`drinsgen.estimation.glr.COMPILED` or
        :data:`~drinsgen.estimation.glr.REFERENCE`).
    cusum : callable
        The CUSUM's recursion over a chunk (:func:`~drinsgen.detection.cusum.page_compiled`
        or :func:`~drinsgen.detection.cusum.page_reference`).
    transitions : callable
        The nominal model's Φ_k from A and the step-mean C_s^n
        (:func:`~drinsgen.estimation.transition.joint_transitions_compiled` or
        :func:`~drinsgen.model.error_model.joint_transitions`; the same bits), handed to
        every :class:`~drinsgen.model.nominal.NominalModel` of the run.
    """

    backend: str
    form: str
    truth: TruthSteps
    filter: type[FilterForm]
    diagnosis: Callable
    glr: GlrSteps
    cusum: Callable
    transitions: Callable


def resolve_form(form: str, dtype: torch.dtype) -> str:
    """``covariance`` or ``square_root`` for ``form`` (one of :data:`~drinsgen.estimation.filter.FORMS`)
    in ``dtype``: ``auto`` takes the square-root form in float32, whose 7 digits cannot hold
    the covariance's range (the common modes near their ceiling, the observed differences far
    below), and the covariance form in float64, where that range fits and which is faster.

    Parameters
    ----------
    form : {"auto", "covariance", "square_root"}
        ``filter.form``.
    dtype : torch.dtype
        The filter's arithmetic (``torch.float64`` or ``torch.float32``).

    Returns
    -------
    {"covariance", "square_root"}
    """
    if form not in FORMS:
        raise ValueError(f"filter.form: {form!r}; allowed: {', '.join(FORMS)}")
    if form == "auto":
        return "square_root" if dtype == torch.float32 else "covariance"
    return form


def implementation(backend: str = "auto", device: str = "cpu", form: str = "auto",
                   dtype: torch.dtype = torch.float64) -> Implementation:
    """The stages' implementations for ``backend`` on ``device`` and the filter's ``form``
    in ``dtype``.

    Parameters
    ----------
    backend : {"auto", "compiled", "torch"}
        :data:`drinsgen.backend.BACKENDS`.
    device : str
        ``cpu``, ``cuda`` or ``cuda:N``.
    form : {"auto", "covariance", "square_root"}
        ``filter.form``.
    dtype : torch.dtype
        The filter's arithmetic.

    Returns
    -------
    Implementation
    """
    backend = resolve_backend(backend, device)
    form = resolve_form(form, dtype)
    return Implementation(backend=backend, form=form,
                          truth=COMPILED if backend == "compiled" else REFERENCE,
                          filter=FILTER_FORMS[backend, form],
                          diagnosis=update_compiled if backend == "compiled" else update_reference,
                          glr=GLR_COMPILED if backend == "compiled" else GLR_REFERENCE,
                          cusum=page_compiled if backend == "compiled" else page_reference,
                          transitions=(joint_transitions_compiled if backend == "compiled"
                                       else joint_transitions))


__all__ = ["Implementation", "FILTER_FORMS", "resolve_form", "implementation"]
