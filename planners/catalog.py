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
- ``cost-benefit``: pooled candidates (the paper's and the rich ones); views bought by new
  area per metre of cheapest insertion until they image what Algorithm 1 (M) images from the
  paper's candidates; OR-Tools with K heading copies; straight.
- ``cost-benefit+resample``: as above, the tour alternated with view-point resampling (Bircher
  et al. 2015); straight.

Retired: ``joint`` (selection and ordering in one OR-Tools routing model with optional views
and coverage side constraints). On the committed compare before it was retired (sea, 5 seeds)
its cost was within 1 % of ``ilp+ortools``'s on every terrain and its truth coverage within
0.02, for 2-5 x the calculation time (tank 23.6 s against 5.6 s, vents 99.4 s against
53.6 s): the routing search kept the set cover it started from, so it bought nothing.

Every planner plans for the same uncovered faces (grouped, small groups dropped: the
:class:`~planners.pipeline.Grouping` stage), so the comparison measures the stages. The paper's
planner keeps its own defaults (D = 2 m, M = 15). A new planner is one more entry here and one
line in :mod:`planners.registry`.
"""

from __future__ import annotations

from planners.pipeline import CANDIDATE_STAGES, Pipeline
from planners.stages import (
    ConvexRefinement,
    CostBenefit,
    HeadingTour,
    OmplTransit,
    PaperCandidates,
    PaperOrder,
    PooledCandidates,
    Resampling,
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
COST_BENEFIT = Pipeline(
    "cost-benefit", PooledCandidates(), CostBenefit(), HeadingTour("ortools"), StraightTransit()
)
COST_BENEFIT_RESAMPLE = Pipeline(
    "cost-benefit+resample",
    PooledCandidates(),
    CostBenefit(),
    Resampling("ortools", drop_below=0),
    StraightTransit(),
)

CANDIDATE_STAGES.update(paper=PaperCandidates(), rich=RichCandidates(), pooled=PooledCandidates())
