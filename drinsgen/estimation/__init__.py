"""Estimation: what the integrated navigation computer runs on the observations.

:mod:`.filter` the batched KF / STF / RN-STF on the joint 30-state model,
:mod:`.calibration` the residual normalisation Λ learnt from fault-free residuals,
:mod:`.diagnosis` the modified-Bayes test with its confirmation stage.  These see the
nominal model (transition matrices, H, R) and the observations only, never the truth; the
diagnosis is also handed the labelled onsets, for its bookkeeping only: it splits its
verdicts and ROC scores into before and after the onset, as the stored scores are defined,
and never uses them to decide an alarm.
"""
