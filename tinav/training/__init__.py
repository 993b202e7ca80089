"""The parts of ``python -m tinav.train`` (``tinav.train``): the run's options and the imitation loop."""
