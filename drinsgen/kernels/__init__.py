"""The compiled CPU kernels (Numba), private to the stage that calls each.

One kernel per stage, each tested against the eager reference it replaces:
:mod:`.truth` (the error-state truth, against
:func:`drinsgen.truth.error_state.propagate_reference`),
:mod:`.filter` (the filter step, against
:meth:`drinsgen.estimation.covariance_form.CovarianceForm.step`; the door to its two
forms, :mod:`.filter_covariance` and :mod:`.filter_sqrt`, and their :mod:`.filter_common`),
:mod:`.diagnosis` (against the eager diagnosis), :mod:`.noise` (against the numpy
Philox reference), :mod:`.strapdown` (the mechanisation), :mod:`.glr` and :mod:`.cusum`
(the GLR and CUSUM tests), :mod:`.transition` (the nominal model's Φ_k, against
:func:`drinsgen.model.error_model.joint_transitions`).  :mod:`.lanes` and
:mod:`.elementary` are their shared lane vectors and elementary functions.  Which
implementation runs is chosen once per run by :mod:`drinsgen.implementation`.
"""
