"""`skintrack batch`: many takes tracked and evaluated on Dask distributed (docs/batch.md)."""
