"""Gain tuning: a numerical objective on the batched simulation, an Optuna search on Dask, SITL checks."""
