# Modified-Bayes diagnosis with a confirmation stage, at the paper's settings:
# DiagnosisSettings' defaults (drinsgen/estimation/diagnosis.py; N 60 s, M 160 s, threshold
# 100 for every sensor, one value or 12 in sensor order). Reasoning: docs/filter_choices.md
