"""Example twinbench plug-in: :mod:`.ewma` (an estimator) and :mod:`.residual` (a detector)."""
