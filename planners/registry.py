"""The registry of planners: `available()` and `make(name, **params)`.

Planners are registered by import path, so that a heavy solver (OR-Tools, HiGHS, OMPL, cvxpy)
is imported only when a planner that uses it is made.
"""

from __future__ import annotations

import dataclasses
import importlib

from replan.planning import Planner

__all__ = ["available", "make", "register", "planner_class"]

_PLANNERS: dict[str, str] = {
    "paper": "planners.paper:PaperPlanner",
    "greedy+ortools": "planners.composed:GreedyOrtools",
    "ilp+3opt": "planners.composed:IlpThreeOpt",
    "ilp+ortools": "planners.composed:IlpOrtools",
    "ilp+ortools+ompl": "planners.composed:IlpOrtoolsOmpl",
    "ilp+ortools+ompl+refine": "planners.composed:IlpOrtoolsOmplRefine",
    "joint": "planners.joint:JointPlanner",
}


def register(name: str, target: str) -> None:
    """Register a planner class by ``"module:Class"``; the class has a ``Params`` dataclass."""
    if name in _PLANNERS:
        raise ValueError(f"a planner called {name!r} is registered already")
    if ":" not in target:
        raise ValueError(f"target must be 'module:Class'; got {target!r}")
    _PLANNERS[name] = target


def available() -> list[str]:
    """Names of the registered planners, in registration order."""
    return list(_PLANNERS)


def planner_class(name: str) -> type:
    """The class registered as ``name``; ``KeyError`` listing the known names otherwise."""
    if name not in _PLANNERS:
        raise KeyError(f"unknown planner {name!r}; known planners: {', '.join(_PLANNERS)}")
    module, cls = _PLANNERS[name].split(":")
    return getattr(importlib.import_module(module), cls)


def make(name: str, **params) -> Planner:
    """A planner with the given parameters (the rest at their defaults).

    Raises
    ------
    KeyError
        For an unknown planner, or a parameter the planner does not have (lists the valid ones).
    """
    cls = planner_class(name)
    fields = [f.name for f in dataclasses.fields(cls.Params)]
    unknown = sorted(set(params) - set(fields))
    if unknown:
        raise KeyError(
            f"planner {name!r} has no parameter {', '.join(map(repr, unknown))}; "
            f"its parameters: {', '.join(fields)}"
        )
    return cls(cls.Params(**params))
