"""Shared fixtures: benchmark terrains are built once per test session."""

from __future__ import annotations

from collections.abc import Callable
from functools import cache

import pytest

from replan import terrain
from replan.terrain import Terrain


@pytest.fixture(scope="session")
def load_terrain() -> Callable[[str, int], Terrain]:
    """``load_terrain(name, seed=0)``: :func:`replan.terrain.load`, cached for the session."""

    @cache
    def load(name: str, seed: int = 0) -> Terrain:
        return terrain.load(name, seed)

    return load
