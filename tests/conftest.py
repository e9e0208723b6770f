"""Shared test set-up: the suite runs with the command line's XLA settings (one CPU device
per core, library fusions off), opted in before JAX starts."""

import multiadvisor

multiadvisor.use_all_cores()
