"""Named benchmark terrains, each deterministic for a seed (see :func:`replan.terrain.load`)."""
