"""The registered planners, each a composition of stages (:mod:`planners.stages`).

- ``paper``: eq. 1-5 candidates, one per face; Algorithm 1 (M) per group; nearest neighbour
  per group, groups by start point, 3-opt; straight transit.
- ``greedy+ortools``: rich candidates; Chvátal greedy set cover; OR-Tools with K heading
  copies; straight.
- ``ilp+3opt``: rich; HiGHS 0-1 set cover; nearest neighbour + 3-opt, headings by least turn;
  straight.
- ``ilp+ortools``: rich; HiGHS set cover; OR-Tools with K heading copies; straight.
- ``ilp+ortools+ompl``: as ``ilp+ortools``, OR-Tools on the transit lengths; OMPL transit.
- ``ilp+ortools+ompl+refine``: as above, then cvxpy refinement of the view points.
- ``joint``: rich; HiGHS set cover as the start; one routing model that chooses and orders
  the views; straight.

Every planner plans for the same uncovered faces (grouped, small groups dropped: the
:class:`~planners.pipeline.Grouping` stage), so the comparison measures the stages. The paper's
planner keeps its own defaults (D = 2 m, M = 15). A new planner is one more entry here and one
line in :mod:`planners.registry`.
"""

from __future__ import annotations

from planners.pipeline import Pipeline
from planners.stages import (
    ConvexRefinement,
    HeadingTour,
    JointRouting,
    OmplTransit,
    PaperCandidates,
    PaperOrder,
    RichCandidates,
    Screening,
    SetCover,
    StraightTransit,
)

PAPER = Pipeline("paper", PaperCandidates(), Screening(), PaperOrder(), StraightTransit())
GREEDY_ORTOOLS = Pipeline(
    "greedy+ortools",
    RichCandidates(),
    SetCover("greedy"),
    HeadingTour("ortools"),
    StraightTransit(),
)
ILP_3OPT = Pipeline(
    "ilp+3opt", RichCandidates(), SetCover("ilp"), HeadingTour("3opt"), StraightTransit()
)
ILP_ORTOOLS = Pipeline(
    "ilp+ortools", RichCandidates(), SetCover("ilp"), HeadingTour("ortools"), StraightTransit()
)
ILP_ORTOOLS_OMPL = Pipeline(
    "ilp+ortools+ompl", RichCandidates(), SetCover("ilp"), HeadingTour("ortools"), OmplTransit()
)
ILP_ORTOOLS_OMPL_REFINE = Pipeline(
    "ilp+ortools+ompl+refine",
    RichCandidates(),
    SetCover("ilp"),
    HeadingTour("ortools"),
    OmplTransit(),
    refinement=ConvexRefinement(),
)
JOINT = Pipeline("joint", RichCandidates(), SetCover("ilp"), JointRouting(), StraightTransit())
