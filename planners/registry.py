"""The registry of planners: `available()` and `make(name, **params)`.

A registered planner is either a :class:`~planners.pipeline.Pipeline` (a composition of stages:
every planner shipped, in :mod:`planners.catalog`) or a class with a ``Params`` dataclass that
takes its parameters (any planner written from scratch). Entries are import paths, so that a
heavy solver is imported only when a planner that uses it is made.
"""

from __future__ import annotations

import dataclasses
import importlib

from replan.planning import Planner

__all__ = ["available", "make", "register", "planner_class"]

_PLANNERS: dict[str, str] = {
    "paper": "planners.catalog:PAPER",
    "greedy+ortools": "planners.catalog:GREEDY_ORTOOLS",
    "ilp+3opt": "planners.catalog:ILP_3OPT",
    "ilp+ortools": "planners.catalog:ILP_ORTOOLS",
    "ilp+ortools+ompl": "planners.catalog:ILP_ORTOOLS_OMPL",
    "ilp+ortools+ompl+refine": "planners.catalog:ILP_ORTOOLS_OMPL_REFINE",
    "cost-benefit": "planners.catalog:COST_BENEFIT",
    "cost-benefit+resample": "planners.catalog:COST_BENEFIT_RESAMPLE",
}


def register(name: str, target: str) -> None:
    """Register a planner by ``"module:attribute"``: a pipeline, or a class with ``Params``."""
    if name in _PLANNERS:
        raise ValueError(f"a planner called {name!r} is registered already")
    if ":" not in target:
        raise ValueError(f"target must be 'module:attribute'; got {target!r}")
    _PLANNERS[name] = target


def available() -> list[str]:
    """Names of the registered planners, in registration order."""
    return list(_PLANNERS)


def planner_class(name: str):
    """What is registered as ``name`` (a pipeline with its defaults, or a class); either has
    ``Params``, the dataclass of its parameters. ``KeyError`` listing the known names otherwise."""
    if name not in _PLANNERS:
        raise KeyError(f"unknown planner {name!r}; known planners: {', '.join(_PLANNERS)}")
    module, attribute = _PLANNERS[name].split(":")
    return getattr(importlib.import_module(module), attribute)


def make(name: str, **params) -> Planner:
    """A planner with the given parameters (the rest at their defaults). A pipeline also takes
    ``candidates`` (``"paper"``, ``"rich"`` or ``"pooled"``,
    :data:`planners.pipeline.CANDIDATE_STAGES`): its candidate stage replaced by that one.

    Raises
    ------
    KeyError
        For an unknown planner, or a parameter the planner does not have (lists the valid ones).
    ValueError
        For a value its stage rejects.
    """
    target = planner_class(name)
    if not isinstance(target, type):
        return target.with_params(params)
    fields = [f.name for f in dataclasses.fields(target.Params)]
    unknown = sorted(set(params) - set(fields))
    if unknown:
        raise KeyError(
            f"planner {name!r} has no parameter {', '.join(map(repr, unknown))}; "
            f"its parameters: {', '.join(fields)}"
        )
    return target(target.Params(**params))
