"""Studies of many runs: sweeps over scenario keys and start configurations.

:mod:`dqlqr.studies.sweep` builds the grid, runs it in batches through the one closed loop
(:func:`dqlqr.simulate_many`) and keeps the results file; :mod:`dqlqr.studies.cluster` sends
the batches to Dask workers.
"""
