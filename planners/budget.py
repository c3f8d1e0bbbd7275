"""The planning budget: one deadline that every stage, solver and loop of a plan obeys.

A plan makes one :class:`Budget` from ``PlanningProblem.time_limit_s``; a stage hands a
library its part as seconds (:meth:`Budget.seconds`, for OR-Tools, HiGHS, PyVRP), asks
:meth:`Budget.spent` between the steps of its own loops, and gives each sub-task a
:meth:`Budget.child`, which never ends after its parent (as PyVRP's stopping criteria compose).
There is no other clock: a solver's own limit is a cap within the budget, and a limit that
makes results reproducible is a count of work (solutions, iterations, motion checks), never
seconds, so a plan the budget does not stop is the same on any machine at any load.

The deadline is on the monotonic clock, which is one clock for every process of a machine, so a
budget pickled to a worker process (a tile) keeps its deadline.
"""

from __future__ import annotations

import math
import numbers
import time
from collections.abc import Callable, Iterator

#: The least time a stage that starts after the budget ran out is given: enough for a
#: library to return its first (best so far) answer and say it stopped at its limit.
MIN_S = 1e-3


class Budget:
    """``time_limit_s`` of wall clock from when it is made (or up to ``deadline``, a
    :func:`time.monotonic` instant, if that comes first).

    Raises
    ------
    ValueError
        If ``time_limit_s`` is not a positive finite number.
    """

    __slots__ = ("time_limit_s", "deadline")

    def __init__(self, time_limit_s: float, *, deadline: float | None = None):
        if (
            isinstance(time_limit_s, bool)
            or not isinstance(time_limit_s, numbers.Real)
            or not (math.isfinite(time_limit_s) and time_limit_s > 0)
        ):
            raise ValueError(f"time_limit_s must be positive and finite; got {time_limit_s!r}")
        self.time_limit_s = float(time_limit_s)
        end = time.monotonic() + self.time_limit_s
        self.deadline = end if deadline is None else min(end, float(deadline))

    def __repr__(self) -> str:
        return f"Budget({self.time_limit_s:g} s, {self.remaining_s():.3f} s left)"

    def remaining_s(self) -> float:
        """Seconds left, at least :data:`MIN_S`."""
        return max(self.deadline - time.monotonic(), MIN_S)

    def spent(self) -> bool:
        """Whether the deadline has passed: the ``stop`` a loop asks between its steps."""
        return time.monotonic() >= self.deadline

    def seconds(self, limit_s: float | None = None) -> float:
        """A library's time limit: ``limit_s`` (None: none of its own) capped by what is left."""
        left = self.remaining_s()
        return left if limit_s is None else max(min(float(limit_s), left), MIN_S)

    def child(
        self, share: float = 1.0, *, limit_s: float | None = None, reserve_s: float = 0.0
    ) -> Budget:
        """A budget for a part of the work: ``share`` of what is left, at most ``limit_s``,
        ending ``reserve_s`` before this one (kept for the work after it); never after this
        budget's deadline, and at least :data:`MIN_S`."""
        if not (0.0 < share <= 1.0):
            raise ValueError(f"share must be in (0, 1]; got {share!r}")
        if reserve_s < 0 or (limit_s is not None and limit_s <= 0):
            raise ValueError(f"reserve_s >= 0 and limit_s > 0 needed; got {reserve_s}, {limit_s}")
        now = time.monotonic()
        left = max(self.deadline - now, 0.0)
        part = max(min(share * left, left - reserve_s), MIN_S)
        if limit_s is not None:
            part = min(part, float(limit_s))
        return Budget(part, deadline=now + part)


def chunks(n: int, size: int, stop: Callable[[], bool] | None = None) -> Iterator[slice]:
    """Slices of ``size`` items over ``range(n)`` in order: the first always, each next one
    only while ``stop()`` (a budget's ``spent``; None: never) says go on. The loops that work
    through a stage's items until the budget is spent walk these; the last slice's ``stop``
    is how many items were done."""
    for start in range(0, n, size):
        if start and stop is not None and stop():
            return
        yield slice(start, min(start + size, n))
