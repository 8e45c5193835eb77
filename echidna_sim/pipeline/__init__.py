"""The end-to-end run: the run configuration, resumable verified stages in a locked folder, the
driver and its verdict, the report, and sweeps on Dask."""
