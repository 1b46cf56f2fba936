"""Scoring of drinsgen datasets: detection, false alarms, isolation, delay, ROC, Table 2."""
