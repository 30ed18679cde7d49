"""Batch jobs: job files and sweeps, executors (local processes, Dask), resumable runs."""
