"""Campaigns: many runs from one TOML spec (Monte Carlo, sweeps, gain tuning), on a local pool or Dask.

In the order data flows: spec (the TOML file, checked), sampling (each run's inputs), engine (local pool
or Dask; rows written as they come), worker (one run: scripts/campaign_runner.py, metrics from `log
analyze`), store (runs.csv / runs.parquet, resume), summary (HTML), tune (scipy.optimize), cli.
"""
