"""Identification: joint logs in and out, signal conditioning, regressors, CasADi fits."""
