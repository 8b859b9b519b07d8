"""Optuna sweeps of one config key each, on the harness's trial runner (`python -m sweeps NAME`).

- `spaces`: what a sweep varies, read from a yaml file of harness/conf/sweep (or any path): the key, its distribution or
  grid, the base overrides, the values tried first, the report's axis. Adding a sweep is adding a file.
- `storage`: the Optuna storage many workers share: atomic trial claims on SQLite, heartbeats that spare live workers.
- `study`: the study's settings as stored, its queue, the objective (the paper's Fig. 3 metric) and the worker loop.
- `report`: `sweep_<name>.md`, its figure and a CSV, read back from the study and the trials' run folders.
"""
