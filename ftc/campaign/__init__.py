"""Robustness campaigns: executors (serial, processes, Dask), the result store, the summary,
and the end-to-end run with resume.
"""
