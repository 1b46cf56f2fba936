"""Estimation: what the integrated navigation computer runs on the observations.

:mod:`.filter` the batched KF / STF / RN-STF on the joint 30-state model,
:mod:`.calibration` the residual normalisation Λ learnt from fault-free residuals,
:mod:`.diagnosis` the modified-Bayes test with its confirmation stage.  These see the
nominal model (transition matrices, H, R) and the observations only, never the truth.
"""
