"""Scenarios: the data model, the file loader, the built-ins and the generated families.

``ScenarioSource.resolve(spec)`` accepts a built-in name (``"corridor"``), a generated family
(``"random_corridor"``), a path to a scenario file, a dict in the file format, or a
:class:`Scenario`.  The env calls :meth:`ScenarioSource.draw` at every reset; fixed scenarios
return themselves, generated ones draw a new world from the reset's random generator.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..formations import FormationLibrary
from ..geometry import ObstacleSet
from .builtin import BUILTIN_SPECS, builtin_scenario, paper_world
from .generated import GENERATORS
from .schema import (
    Box,
    Cylinder,
    Scenario,
    ScenarioError,
    TeamStart,
    Wall,
    load_scenario_file,
    scenario_from_dict,
    validate_geometry,
)

__all__ = [
    "Box",
    "Cylinder",
    "Wall",
    "Scenario",
    "ScenarioError",
    "ScenarioSource",
    "TeamStart",
    "SCENARIO_NAMES",
    "load_scenario_file",
    "scenario_from_dict",
    "validate_geometry",
    "paper_world",
    "place_team",
    "describe_scenarios",
]

#: every built-in name, fixed worlds first
SCENARIO_NAMES: tuple[str, ...] = tuple(BUILTIN_SPECS) + tuple(GENERATORS)


@dataclass(frozen=True)
class ScenarioSource:
    """Where the env's worlds come from.

    Attributes:
        name: scenario name.
        fixed: the scenario, if it does not change between resets.
        generator: ``f(rng, num_robots, **kwargs) -> Scenario`` for generated families.
        kwargs: extra generator parameters (``min_width``...).
    """

    name: str
    fixed: Scenario | None = None
    generator: Callable[..., Scenario] | None = None
    kwargs: dict = field(default_factory=dict)

    @staticmethod
    def resolve(spec: str | Path | dict | Scenario, **kwargs: Any) -> ScenarioSource:
        if isinstance(spec, Scenario):
            return ScenarioSource(spec.name, fixed=spec)
        if isinstance(spec, dict):
            sc = scenario_from_dict(spec)
            return ScenarioSource(sc.name, fixed=sc)
        if isinstance(spec, (str, Path)):
            s = str(spec)
            if s in BUILTIN_SPECS:
                if kwargs:
                    raise ValueError(f"scenario {s!r} takes no parameters, got {sorted(kwargs)}")
                return ScenarioSource(s, fixed=builtin_scenario(s))
            if s in GENERATORS:
                return ScenarioSource(s, generator=GENERATORS[s], kwargs=dict(kwargs))
            p = Path(s)
            if p.suffix.lower() in (".json", ".toml", ".yaml", ".yml") or p.exists():
                sc = load_scenario_file(p)
                return ScenarioSource(sc.name, fixed=sc)
            raise ScenarioError(
                f"scenario: unknown scenario {s!r}; built-ins: {', '.join(SCENARIO_NAMES)} "
                "(or give a path to a .json/.toml/.yaml file)"
            )
        raise ScenarioError(f"scenario: expected a name, a path, a dict or a Scenario, got {type(spec).__name__}")

    def draw(self, rng: np.random.Generator, num_robots: int) -> Scenario:
        if self.fixed is not None:
            return self.fixed.with_num_robots(num_robots)
        return self.generator(rng, num_robots, **self.kwargs)  # type: ignore[misc]


def place_team(
    scenario: Scenario, world: ObstacleSet, library: FormationLibrary, radius: float, clearance: float = 0.1
) -> tuple[np.ndarray, str]:
    """Start positions of the team, laid out in the scenario's starting formation.

    The formation's slot centroid sits on ``team.start``, rotated to ``team.heading_deg``; robot
    i takes slot i.  Every robot must keep ``radius + clearance`` from obstacles and the bounds.
    If the requested formation does not fit there (a large team in a small room), the search
    goes on deterministically: the other library formations (closest in width first), then the
    centre shifted along and across the heading by up to 3 m in 0.25 m steps (nearest first),
    then the same with a clearance of 0.02 m.

    Returns:
        ``(positions (N, 2), name of the formation used)``.

    Raises:
        ScenarioError: ``team.formation`` unknown, or no formation fits near ``team.start``.
    """
    t = scenario.team
    if t.formation not in library:
        raise ScenarioError(f"team.formation: unknown formation {t.formation!r}; library: {library.names}"
                            + (f", and the aliases {library.aliases}" if library.aliases else ""))
    first = library[t.formation]
    heading = np.radians(t.heading_deg)
    fwd = np.array([np.cos(heading), np.sin(heading)])
    left = np.array([-fwd[1], fwd[0]])
    forms = [first] + sorted((f for f in library if f is not first), key=lambda f: (abs(f.width - first.width), f.width))
    steps = np.arange(-12, 13) * 0.25
    offsets = sorted(((a, b) for a in steps for b in steps), key=lambda ab: (abs(ab[0]) + abs(ab[1]), ab[0], ab[1]))
    start = np.asarray(t.start, float)
    for margin in (clearance, min(clearance, 0.02)):
        for da, db in offsets:
            centre = start + da * fwd + db * left
            for f in forms:
                pos = f.placed(centre, heading)
                if np.all(world.signed_distance(pos) >= radius + margin):
                    return pos, f.name
    raise ScenarioError(
        f"team.start: cannot place {t.num_robots} robots within 3 m of {list(t.start)} in any formation "
        "of the library without touching an obstacle or the bounds"
    )


def describe_scenarios() -> list[tuple[str, str]]:
    """``(name, one-line description)`` of every built-in scenario."""
    out = []
    for name in SCENARIO_NAMES:
        if name in BUILTIN_SPECS:
            out.append((name, BUILTIN_SPECS[name][1]["description"]))
        else:
            doc = (GENERATORS[name].__doc__ or "").strip().splitlines()[0]
            out.append((name, f"generated from the reset seed: {doc}"))
    return out
