"""The studies: many rollouts and what they show.

Owns the summary numbers of a rollout (:mod:`.metrics`), the parameter sweeps on all cores or a
Dask cluster (:mod:`.sweep`), the stability domain by spectral radius and basin
(:mod:`.stability`) and the speed benchmark (:mod:`.bench`). It imports the simulation and the
layers below it; only the CLI imports it.
"""
