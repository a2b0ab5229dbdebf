"""The scenario data model and the file loader (JSON, TOML or YAML).

File format (also in the README, "Scenario files"), every field checked on load::

    {
      "name": "corridor",
      "bounds": [[xmin, ymin], [xmax, ymax]],
      "obstacles": [
        {"kind": "wall", "a": [x, y], "b": [x, y], "thickness": 0.15},
        {"kind": "box", "center": [x, y], "size": [sx, sy], "yaw_deg": 0.0},
        {"kind": "cylinder", "center": [x, y], "radius": r}
      ],
      "team": {"num_robots": 4, "start": [x, y], "heading_deg": 0.0, "formation": "line"},
      "goal": [x, y]
    }

Optional fields: top level ``description`` (text) and ``max_cycles`` (episode length in control
steps); on obstacles ``height`` and ``note`` (kept from the paper's world file, ignored by the
2-D model); ``yaw_deg`` defaults to 0.  Anything else is an error.

Every error is a :class:`ScenarioError` whose message starts with the path of the offending
field (``obstacles[3].kind``, ``team.start``, ``goal``).  The geometric checks — start inside an
obstacle, goal outside the bounds, goal unreachable for a single robot — run in
:func:`validate_geometry`, which the loader calls.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ScenarioError",
    "Wall",
    "Box",
    "Cylinder",
    "Obstacle",
    "TeamStart",
    "Scenario",
    "scenario_from_dict",
    "load_scenario_file",
    "validate_geometry",
]


class ScenarioError(ValueError):
    """A scenario file or dict is invalid; the message names the offending field."""


@dataclass(frozen=True)
class Wall:
    """A straight wall: centre line ``a``–``b`` (m), ``thickness`` (m)."""

    a: tuple[float, float]
    b: tuple[float, float]
    thickness: float = 0.15
    kind: str = field(default="wall", init=False)


@dataclass(frozen=True)
class Box:
    """An oriented box: ``center`` (m), full ``size`` (m), ``yaw_deg`` (degrees)."""

    center: tuple[float, float]
    size: tuple[float, float]
    yaw_deg: float = 0.0
    kind: str = field(default="box", init=False)


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder: ``center`` (m), ``radius`` (m)."""

    center: tuple[float, float]
    radius: float
    kind: str = field(default="cylinder", init=False)


Obstacle = Wall | Box | Cylinder


@dataclass(frozen=True)
class TeamStart:
    """Where and how the team starts.

    Attributes:
        num_robots: team size N.
        start: formation centroid at reset, m.
        heading_deg: initial heading of every robot and of the formation, degrees.
        formation: starting formation — a library name (``"line"``, ``"triangle"``, ``"square"``,
            ``"column"``, ``"k3"``) or a generated type k (robots per row).
    """

    num_robots: int
    start: tuple[float, float]
    heading_deg: float = 0.0
    formation: str | int = "line"


@dataclass(frozen=True)
class Scenario:
    """A world, a team start and a goal.

    Attributes:
        name: identifier.
        bounds: ``((xmin, ymin), (xmax, ymax))`` hard boundary, m.
        obstacles: static obstacles.
        team: the team's start.
        goal: goal point of the team centroid, m.
        max_cycles: default episode length in 0.1 s control steps.
        description: one line for listings.
    """

    name: str
    bounds: tuple[tuple[float, float], tuple[float, float]]
    obstacles: tuple[Obstacle, ...]
    team: TeamStart
    goal: tuple[float, float]
    max_cycles: int = 2000
    description: str = ""

    def with_num_robots(self, n: int) -> Scenario:
        return replace(self, team=replace(self.team, num_robots=int(n)))

    def to_dict(self) -> dict[str, Any]:
        """The scenario in the file format (round-trips through :func:`scenario_from_dict`)."""
        obs = []
        for o in self.obstacles:
            if o.kind == "wall":
                obs.append({"kind": "wall", "a": list(o.a), "b": list(o.b), "thickness": o.thickness})
            elif o.kind == "box":
                obs.append({"kind": "box", "center": list(o.center), "size": list(o.size), "yaw_deg": o.yaw_deg})
            else:
                obs.append({"kind": "cylinder", "center": list(o.center), "radius": o.radius})
        return {
            "name": self.name,
            "description": self.description,
            "bounds": [list(self.bounds[0]), list(self.bounds[1])],
            "obstacles": obs,
            "team": {
                "num_robots": self.team.num_robots,
                "start": list(self.team.start),
                "heading_deg": self.team.heading_deg,
                "formation": self.team.formation,
            },
            "goal": list(self.goal),
            "max_cycles": self.max_cycles,
        }


# ---------------------------------------------------------------------------------------------
# parsing helpers: each names the field it reads

def _number(v: Any, where: str, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ScenarioError(f"{where}: expected a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise ScenarioError(f"{where}: must be finite, got {v!r}")
    if positive and x <= 0:
        raise ScenarioError(f"{where}: must be > 0, got {v!r}")
    return x


def _point(v: Any, where: str) -> tuple[float, float]:
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise ScenarioError(f"{where}: expected a point [x, y], got {v!r}")
    return (_number(v[0], f"{where}[0]"), _number(v[1], f"{where}[1]"))


def _fields(d: Any, where: str, required: set[str], optional: set[str]) -> dict:
    if not isinstance(d, dict):
        raise ScenarioError(f"{where or 'scenario'}: expected an object, got {type(d).__name__}")
    prefix = f"{where}." if where else ""
    for k in d:
        if k not in required and k not in optional:
            allowed = ", ".join(sorted(required | optional))
            raise ScenarioError(f"{prefix}{k}: unknown field (allowed: {allowed})")
    for k in sorted(required):
        if k not in d:
            raise ScenarioError(f"{prefix}{k}: missing required field")
    return d


_OBSTACLE_FIELDS = {
    "wall": ({"kind", "a", "b", "thickness"}, {"height", "note"}),
    "box": ({"kind", "center", "size"}, {"yaw_deg", "height", "note"}),
    "cylinder": ({"kind", "center", "radius"}, {"height", "note"}),
}


def _obstacle(d: Any, where: str) -> Obstacle:
    if not isinstance(d, dict):
        raise ScenarioError(f"{where}: expected an object, got {type(d).__name__}")
    kind = d.get("kind")
    if kind not in _OBSTACLE_FIELDS:
        raise ScenarioError(f"{where}.kind: unknown obstacle kind {kind!r} (known: box, cylinder, wall)")
    req, opt = _OBSTACLE_FIELDS[kind]
    _fields(d, where, req, opt)
    if "height" in d:
        _number(d["height"], f"{where}.height")
    if kind == "wall":
        a, b = _point(d["a"], f"{where}.a"), _point(d["b"], f"{where}.b")
        if a == b:
            raise ScenarioError(f"{where}.b: wall end equals its start {a}")
        return Wall(a, b, _number(d["thickness"], f"{where}.thickness", positive=True))
    if kind == "box":
        size = _point(d["size"], f"{where}.size")
        for i, s in enumerate(size):
            if s <= 0:
                raise ScenarioError(f"{where}.size[{i}]: must be > 0, got {s}")
        return Box(_point(d["center"], f"{where}.center"), size, _number(d.get("yaw_deg", 0.0), f"{where}.yaw_deg"))
    return Cylinder(_point(d["center"], f"{where}.center"), _number(d["radius"], f"{where}.radius", positive=True))


def scenario_from_dict(d: Any, check_geometry: bool = True) -> Scenario:
    """Parse and validate a scenario given as a dict in the file format.

    Raises:
        ScenarioError: naming the first offending field.
    """
    _fields(d, "", {"name", "bounds", "obstacles", "team", "goal"}, {"description", "max_cycles"})
    if not isinstance(d["name"], str) or not d["name"]:
        raise ScenarioError(f"name: expected a non-empty string, got {d['name']!r}")
    b = d["bounds"]
    if not isinstance(b, (list, tuple)) or len(b) != 2:
        raise ScenarioError(f"bounds: expected [[xmin, ymin], [xmax, ymax]], got {b!r}")
    lo, hi = _point(b[0], "bounds[0]"), _point(b[1], "bounds[1]")
    if not (lo[0] < hi[0] and lo[1] < hi[1]):
        raise ScenarioError(f"bounds: need xmin < xmax and ymin < ymax, got {[lo, hi]}")
    if not isinstance(d["obstacles"], (list, tuple)):
        raise ScenarioError(f"obstacles: expected a list, got {type(d['obstacles']).__name__}")
    obstacles = tuple(_obstacle(o, f"obstacles[{i}]") for i, o in enumerate(d["obstacles"]))
    t = _fields(d["team"], "team", {"num_robots", "start"}, {"heading_deg", "formation"})
    n = t["num_robots"]
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ScenarioError(f"team.num_robots: expected a positive integer, got {n!r}")
    form = t.get("formation", "line")
    if isinstance(form, bool) or not isinstance(form, (str, int)):
        raise ScenarioError(f"team.formation: expected a formation name or robots-per-row integer, got {form!r}")
    team = TeamStart(n, _point(t["start"], "team.start"), _number(t.get("heading_deg", 0.0), "team.heading_deg"), form)
    mc = d.get("max_cycles", 2000)
    if isinstance(mc, bool) or not isinstance(mc, int) or mc < 1:
        raise ScenarioError(f"max_cycles: expected a positive integer, got {mc!r}")
    desc = d.get("description", "")
    if not isinstance(desc, str):
        raise ScenarioError(f"description: expected a string, got {desc!r}")
    sc = Scenario(d["name"], (lo, hi), obstacles, team, _point(d["goal"], "goal"), mc, desc)
    if check_geometry:
        validate_geometry(sc)
    return sc


def validate_geometry(sc: Scenario, robot_radius: float = 0.105) -> None:
    """Check start, goal and reachability against the obstacles.

    Raises:
        ScenarioError: ``team.start`` inside an obstacle or outside the bounds, ``goal`` outside the
            bounds or inside an obstacle, ``goal`` unreachable for a single robot.
    """
    from ..geometry import ObstacleSet
    from ..guidance import GuidanceConfig, OccupancyGrid, PathNotFound, plan_path

    (x0, y0), (x1, y1) = sc.bounds
    for where, p in (("team.start", sc.team.start), ("goal", sc.goal)):
        if not (x0 < p[0] < x1 and y0 < p[1] < y1):
            raise ScenarioError(f"{where}: {list(p)} is outside the bounds {[list(sc.bounds[0]), list(sc.bounds[1])]}")
    world = ObstacleSet.from_obstacles(list(sc.obstacles), np.asarray(sc.bounds))
    d_start, d_goal = world.signed_distance(np.array([sc.team.start, sc.goal]))
    if d_start < robot_radius:
        raise ScenarioError(f"team.start: {list(sc.team.start)} is inside or within a robot radius of an obstacle")
    if d_goal < robot_radius:
        raise ScenarioError(f"goal: {list(sc.goal)} is inside or within a robot radius of an obstacle")
    cfg = GuidanceConfig()
    grid = OccupancyGrid.build(world, robot_radius + cfg.margin, cfg.resolution)
    try:
        plan_path(grid, np.asarray(sc.team.start), np.asarray(sc.goal), cfg)
    except PathNotFound as e:
        raise ScenarioError(f"goal: unreachable for a single robot ({e})") from None


def load_scenario_file(path: str | Path, check_geometry: bool = True) -> Scenario:
    """Load a scenario from a ``.json``, ``.toml`` or ``.yaml``/``.yml`` file."""
    p = Path(path)
    if not p.is_file():
        raise ScenarioError(f"scenario file {str(p)!r} does not exist")
    text = p.read_text(encoding="utf-8")
    suffix = p.suffix.lower()
    try:
        if suffix == ".json":
            data = json.loads(text)
        elif suffix == ".toml":
            import tomllib

            data = tomllib.loads(text)
        elif suffix in (".yaml", ".yml"):
            try:
                import yaml
            except ImportError:  # pragma: no cover - optional
                raise ScenarioError(f"{p.name}: reading YAML needs PyYAML (pip install pyyaml)") from None
            data = yaml.safe_load(text)
        else:
            raise ScenarioError(f"{p.name}: unknown scenario file type {suffix!r} (use .json, .toml or .yaml)")
    except ScenarioError:
        raise
    except Exception as e:  # the parsers' own errors carry the line number
        raise ScenarioError(f"{p.name}: cannot parse: {e}") from None
    return scenario_from_dict(data, check_geometry=check_geometry)
