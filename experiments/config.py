"""An experiment's configuration: terrains × planner grids × mission grid × seeds, and the runs
it expands to (:class:`RunSpec`, each with a stable :attr:`RunSpec.run_id`)."""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from replan.mission import MissionConfig
from replan.vehicle import TRI_TON, Vehicle

__all__ = ["ExperimentConfig", "PlannerSpec", "RunSpec", "canonical_json", "vehicle_digest"]

#: MissionConfig fields that :func:`replan.mission.observe_initial` reads: runs that agree on
#: them (and on terrain and seed) share one survey and mesh.
_SURVEY_FIELDS = (
    "survey_altitude_m",
    "survey_pattern",
    "survey_overlap",
    "profile",
    "reconstruct",
    "criteria",
    "plan_on_truth",
    "navigation",
)


#: MissionConfig fields (and ``reconstruct.noise`` fields) added after runs were first
#: committed, with the value every run before them had implicitly: a run whose option keeps
#: that value hashes as it did, so that committed results stay the runs the code asks for.
def _later_fields() -> dict[str, Any]:
    from replan.navigation import NavigationParams

    return {
        "min_round_gain": 0.0,
        "min_gain_per_m": 0.0,
        "dive_budget_s": None,
        "risk": None,
        "navigation": dataclasses.asdict(NavigationParams()),
        "robust_views": False,
    }


_LATER_NOISE_FIELDS = ("method", "line_radius_m", "plane_neighbours", "plane_tol_m", "plane_ratio")


def mission_identity(mission: MissionConfig) -> dict[str, Any]:
    """The MissionConfig as a run id hashes it: its fields, less those added later that keep
    the value runs had before them (:func:`_later_fields`)."""
    from replan.reconstruct import NoiseParams

    spec = dataclasses.asdict(mission)
    for name, before in _later_fields().items():
        if name in spec and spec[name] == before:
            del spec[name]
    noise = spec.get("reconstruct", {}).get("noise", {})
    default_noise = dataclasses.asdict(NoiseParams())
    for name in _LATER_NOISE_FIELDS:
        if name in noise and noise[name] == default_noise.get(name):
            del noise[name]
    return spec


def canonical_json(value: Any) -> str:
    """Canonical JSON: sorted keys, numpy scalars as Python numbers, dataclasses as dicts."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=_json_default)


def _json_default(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple | set | frozenset):
        return list(value)
    raise TypeError(f"cannot write {type(value).__name__} {value!r} as JSON")


def vehicle_digest(vehicle: Vehicle) -> str:
    """16 hex digits that change with any value of ``vehicle`` (its fields, hull, cameras and
    lasers): what identifies a run's vehicle when it is not Tri-TON."""
    return hashlib.sha256(canonical_json(vehicle).encode()).hexdigest()[:16]


def _other_vehicle(vehicle: Vehicle | None) -> Vehicle | None:
    """``vehicle`` unless it is Tri-TON's (None, or equal to :data:`TRI_TON`): the runs of
    Tri-TON keep the ids they had before runs named a vehicle."""
    return None if vehicle is None or vehicle == TRI_TON else vehicle


def _check_vehicle(vehicle: Any, owner: str) -> None:
    if vehicle is not None and not isinstance(vehicle, Vehicle):
        raise ValueError(f"{owner}: vehicle must be a Vehicle or None; got {vehicle!r}")


def _freeze_grid(grid: Mapping[str, Sequence] | Sequence[tuple[str, Sequence]]) -> tuple:
    """A grid as a tuple of ``(name, tuple(values))``, in the given order."""
    items = grid.items() if isinstance(grid, Mapping) else grid
    frozen = []
    for name, values in items:
        if isinstance(values, str | bytes) or not isinstance(values, Sequence | range):
            raise ValueError(f"grid values of {name!r} must be a list of values; got {values!r}")
        frozen.append((str(name), tuple(values)))
    return tuple(frozen)


def _combinations(grid: tuple) -> list[tuple[tuple[str, Any], ...]]:
    """Every combination of a frozen grid, the last parameter varying fastest."""
    names = [name for name, _ in grid]
    return [
        tuple(zip(names, combo, strict=True)) for combo in itertools.product(*(v for _, v in grid))
    ]


@dataclass(frozen=True)
class PlannerSpec:
    """A registered planner and a grid over its parameters: every combination is one run.

    Attributes
    ----------
    name : str
        A name from :func:`planners.available`.
    grid : mapping of str to sequence
        Parameter name -> values to try; stored as a tuple of ``(name, tuple(values))``. The
        parameters not in it keep their defaults. Empty: one run with the defaults.
    label : str, optional
        How the planner appears in tables (default ``name``).
    """

    name: str
    grid: Mapping[str, Sequence] | tuple = field(default_factory=dict)
    label: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "grid", _freeze_grid(self.grid))
        if self.label is None:
            object.__setattr__(self, "label", self.name)

    def combinations(self) -> list[dict[str, Any]]:
        """The parameter combinations, in a deterministic order."""
        return [dict(c) for c in _combinations(self.grid)]


@dataclass(frozen=True)
class RunSpec:
    """One run: a planner with given parameters on a terrain with a seed.

    Attributes
    ----------
    terrain : str
    planner : str
        The registered name.
    label : str
        How the planner appears in tables.
    params : tuple of (str, value)
        The planner parameters set by the grid.
    mission_params : tuple of (str, value)
        The MissionConfig fields set by the mission grid.
    mission : MissionConfig
        The whole mission configuration (the experiment's, with ``mission_params`` applied).
    seed : int
    vehicle : Vehicle or None
        The vehicle flown; None: :data:`replan.vehicle.TRI_TON`.
    """

    terrain: str
    planner: str
    label: str
    params: tuple[tuple[str, Any], ...]
    mission_params: tuple[tuple[str, Any], ...]
    mission: MissionConfig
    seed: int
    vehicle: Vehicle | None = None

    def __post_init__(self) -> None:
        _check_vehicle(self.vehicle, f"run of {self.planner!r} on {self.terrain!r}")

    @property
    def flown_vehicle(self) -> Vehicle:
        """The vehicle the run flies: :attr:`vehicle`, or Tri-TON."""
        return TRI_TON if self.vehicle is None else self.vehicle

    @property
    def run_id(self) -> str:
        """A stable hash of everything that determines the run's result (and its label); the
        vehicle (:func:`vehicle_digest`) enters only when it is not Tri-TON, so that Tri-TON's
        runs keep their ids."""
        spec = {
            "terrain": self.terrain,
            "planner": self.planner,
            "label": self.label,
            "params": dict(self.params),
            "mission": mission_identity(self.mission),
            "seed": self.seed,
        }
        if (other := _other_vehicle(self.vehicle)) is not None:
            spec["vehicle"] = vehicle_digest(other)
        return hashlib.sha256(canonical_json(spec).encode()).hexdigest()[:16]

    @property
    def survey_key(self) -> str:
        """Runs with the same key share the same survey and mesh."""
        fields = {name: getattr(self.mission, name) for name in _SURVEY_FIELDS}
        key = {"terrain": self.terrain, "seed": self.seed, "mission": fields}
        if (other := _other_vehicle(self.vehicle)) is not None:
            key["vehicle"] = vehicle_digest(other)
        return canonical_json(key)


@dataclass(frozen=True)
class ExperimentConfig:
    """An experiment: terrains × planners (with their grids) × mission grid × seeds.

    Attributes
    ----------
    name : str
        Results go to ``results/NAME/``.
    terrains : tuple of str
        Names from :func:`replan.terrain.available`.
    planners : tuple of PlannerSpec
    seeds : tuple of int
    mission : MissionConfig
        Mission options shared by every run.
    mission_grid : mapping of str to sequence
        Grid over MissionConfig fields (e.g. ``turn_weight_m_per_rad``); each combination is
        run with each planner combination. Stored as a tuple of ``(name, tuple(values))``.
    vehicle : Vehicle or None
        The vehicle every run flies (e.g. from a vehicle file,
        :func:`replan.vehicle_file.load_vehicle`); None: :data:`replan.vehicle.TRI_TON`.
    """

    name: str
    terrains: tuple[str, ...]
    planners: tuple[PlannerSpec, ...]
    seeds: tuple[int, ...] = (0,)
    mission: MissionConfig = field(default_factory=MissionConfig)
    mission_grid: Mapping[str, Sequence] | tuple = field(default_factory=dict)
    vehicle: Vehicle | None = None

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name or self.name.startswith("."):
            raise ValueError(f"an experiment name is a plain folder name; got {self.name!r}")
        _check_vehicle(self.vehicle, f"experiment {self.name!r}")
        terrains = (self.terrains,) if isinstance(self.terrains, str) else self.terrains
        object.__setattr__(self, "terrains", tuple(terrains))
        specs = (self.planners,) if isinstance(self.planners, PlannerSpec) else self.planners
        specs = tuple(PlannerSpec(s) if isinstance(s, str) else s for s in specs)
        object.__setattr__(self, "planners", specs)
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        object.__setattr__(self, "mission_grid", _freeze_grid(self.mission_grid))

    def runs(self) -> list[RunSpec]:
        """Every run, ordered terrain, seed, mission combination, planner, planner combination
        (so that runs sharing a survey are neighbours)."""
        out = []
        for terrain, seed in itertools.product(self.terrains, self.seeds):
            for mission_params in _combinations(self.mission_grid):
                mission = self.mission.replace(**dict(mission_params))
                for spec in self.planners:
                    for params in _combinations(spec.grid):
                        out.append(
                            RunSpec(
                                terrain=terrain,
                                planner=spec.name,
                                label=spec.label,
                                params=params,
                                mission_params=mission_params,
                                mission=mission,
                                seed=seed,
                                vehicle=self.vehicle,
                            )
                        )
        return out

    def validate(self) -> None:
        """Check names and grids before anything runs.

        Raises
        ------
        KeyError
            An unknown terrain, planner, planner parameter or MissionConfig field (the message
            lists the valid ones).
        ValueError
            An empty list of terrains, planners or seeds, an empty grid, or a parameter value
            its dataclass rejects.
        """
        import planners
        from replan import terrain as terrains

        for what, values in (("terrains", self.terrains), ("planners", self.planners)):
            if not values:
                raise ValueError(f"experiment {self.name!r} has no {what}")
        if not self.seeds:
            raise ValueError(f"experiment {self.name!r} has no seeds")
        known_terrains = terrains.available()
        for name in self.terrains:
            if name not in known_terrains:
                raise KeyError(
                    f"unknown terrain {name!r}; known terrains: {', '.join(known_terrains)}"
                )
        mission_fields = [f.name for f in dataclasses.fields(MissionConfig)]
        for name, values in self.mission_grid:
            if name not in mission_fields:
                raise KeyError(
                    f"MissionConfig has no field {name!r}; its fields: {', '.join(mission_fields)}"
                )
            if not values:
                raise ValueError(f"the mission grid of {name!r} is empty")
        for spec in self.planners:
            cls = planners.planner_class(spec.name)
            fields = [f.name for f in dataclasses.fields(cls.Params)]
            for name, values in spec.grid:
                if name not in fields:
                    raise KeyError(
                        f"planner {spec.name!r} has no parameter {name!r}; "
                        f"its parameters: {', '.join(fields)}"
                    )
                if not values:
                    raise ValueError(f"the grid of {spec.name!r} parameter {name!r} is empty")
            for params in spec.combinations():
                cls.Params(**params)  # a value the planner rejects fails here, not in a worker
        labels = {}
        for spec in self.planners:
            if labels.setdefault(spec.label, spec.name) != spec.name:
                raise ValueError(
                    f"label {spec.label!r} is used by planners {labels[spec.label]!r} and "
                    f"{spec.name!r}; give them distinct labels"
                )
        for mission_params in _combinations(self.mission_grid):
            self.mission.replace(**dict(mission_params))
