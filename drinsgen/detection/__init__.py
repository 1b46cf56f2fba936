"""Fault detectors behind one interface, and the bookkeeping that scores them alike.

The detection room sits after estimation: a detector consumes what the navigation
computer's filters make of the observations (never the truth or the labels) and answers
with a normalised statistic and a blamed sensor per step (:mod:`.base`).  Built in:
:mod:`.bayes` (the paper's modified-Bayes test behind each filter variant), :mod:`.chi2`
(windowed χ² on the normalised innovation), :mod:`.cusum` (per-sensor CUSUM on the bias
estimates), :mod:`.glr` (Willsky & Jones's generalised likelihood ratio test for a bias
step, in the pass only) and :mod:`.learned` (a classifier fitted on a training split), all run either
in the generating pass (``detectors=[...]``) or over a stored dataset (:mod:`.offline`;
the ``drinsgen-detect`` command, :mod:`.app`).  The learned one runs only offline, and so
do the two on the raw observations z alone (:mod:`.observations`: interval means of z in
units of its σ and their change, on z's own time axis): :mod:`.sequence` (a causal
dilated 1-D convolutional network, TCN, trained on a ``train`` split, its threshold set
on ``val`` at a stated false-alarm rate, blaming a sensor with a 13-class head) and
:mod:`.window` (the ``ruptures`` library's sliding-window change-point score, the
off-the-shelf baseline, detection only, its threshold set on a training split's fault-free
runs).  Each of the three is fitted first (``drinsgen-detect fit=true``) into a model file.
"""

from __future__ import annotations

from ..estimation.diagnosis import DiagnosisSettings, update_reference
from ..estimation.glr import REFERENCE as GLR_REFERENCE
from ..estimation.glr import GlrSteps
from .base import AlarmTracker, Detector, DetectorInput, DetectorMeta, decision
from .bayes import BayesDetector
from .chi2 import Chi2Detector
from .cusum import CusumDetector, page_reference
from .glr import VARIANT as GLR_VARIANT
from .glr import GlrDetector
from .settings import DETECTORS, IN_PASS, OFFLINE_ONLY, VARIANT_OF, DetectionSettings


def make_detector(name: str, detection: DetectionSettings, diagnosis: DiagnosisSettings,
                  diagnosis_step=update_reference, glr_steps: GlrSteps = GLR_REFERENCE,
                  cusum_page=page_reference):
    """The built-in detector ``name`` (one of :data:`IN_PASS`) with its settings.

    Parameters
    ----------
    name : str
        One of :data:`IN_PASS`: a modified-Bayes test (``<variant>_bayes``), ``chi2``,
        ``cusum`` or ``glr``.
    detection : DetectionSettings
        The detectors' settings (``chi2``, ``cusum``, ``glr``).
    diagnosis : DiagnosisSettings
        The modified-Bayes test's settings.
    diagnosis_step : callable
        The modified-Bayes update a Bayes detector computes d with when its input brings
        none (the run's, :mod:`drinsgen.implementation`).
    glr_steps : GlrSteps
        The GLR test's gains and bank (the run's, :mod:`drinsgen.implementation`).
    cusum_page : callable
        The CUSUM's recursion over a chunk (:func:`~drinsgen.detection.cusum.page_reference`
        or :func:`~drinsgen.detection.cusum.page_compiled`: the run's).

    Returns
    -------
    Detector

    Raises
    ------
    ValueError
        ``name`` is not a built-in detector.
    """
    if name in VARIANT_OF:
        return BayesDetector(name, VARIANT_OF[name], diagnosis, diagnosis_step)
    if name == "chi2":
        return Chi2Detector(detection.chi2)
    if name == "cusum":
        return CusumDetector(detection.cusum, cusum_page)
    if name == "glr":
        return GlrDetector(detection.glr, glr_steps)
    raise ValueError(f"detector: {name!r}; allowed: {', '.join(IN_PASS)}")


def variant_needed(name: str, detection: DetectionSettings) -> str:
    """The filter variant whose outputs detector ``name`` reads.

    Parameters
    ----------
    name : str
        A detector of :data:`IN_PASS`.
    detection : DetectionSettings
        The detectors' settings (``chi2.variant``, ``cusum.variant``).

    Returns
    -------
    str: a variant of :data:`~drinsgen.estimation.filter.VARIANTS`.
    """
    if name in VARIANT_OF:
        return VARIANT_OF[name]
    return {"chi2": detection.chi2.variant, "cusum": detection.cusum.variant,
            "glr": GLR_VARIANT}[name]


__all__ = ["AlarmTracker", "Detector", "DetectorInput", "DetectorMeta", "BayesDetector",
           "Chi2Detector", "CusumDetector", "GlrDetector", "DETECTORS", "IN_PASS", "OFFLINE_ONLY",
           "make_detector", "variant_needed", "decision"]
