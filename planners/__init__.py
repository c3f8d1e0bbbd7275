"""The contenders: view points, selection, ordering, transit, refinement, and the planners
composed from them, behind the registry (`available`, `make`)."""

from planners.registry import available, make, planner_class, register

__all__ = ["available", "make", "planner_class", "register"]
