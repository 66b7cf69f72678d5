"""Studies of many runs: sweeps over scenario keys and start configurations.

:mod:`~dqlqr.studies.axes` parses and checks what is swept; :mod:`~dqlqr.studies.sweep`
builds the grid and runs it in batches through the one closed loop
(:func:`dqlqr.simulate_many`); :mod:`~dqlqr.studies.results` keeps the rows, their file and
the frontier; :mod:`~dqlqr.studies.cluster` sends the batches to Dask workers.
"""
