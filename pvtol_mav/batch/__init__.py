"""Batch work: many flights or trials at once, on Dask distributed — fault-injection campaigns (``campaign``), gain
tuning with Optuna (``tuning``), fuzzing (``fuzz``); ``cluster`` runs the tasks, ``sitl_flight`` is one flight
against its own built-in SITL. Nothing here runs in the service that flies a vehicle."""
