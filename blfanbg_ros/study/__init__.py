"""Parameter studies over the offline core: ``blfanbg sweep``.

``spec`` reads a sweep spec, ``points`` expands it into validated points, ``run``
runs one point (in a worker), ``store`` keeps the results as Parquet parts,
``backends`` runs points on a local process pool or a Dask cluster, ``sweep``
ties them together and ``plot`` draws a results directory.  Imports core and
bag, never ros/; this module imports nothing heavy (pyarrow and dask load in the
modules that use them).
"""
