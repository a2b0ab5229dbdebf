"""Built-in scenarios: the paper's worlds with a start and a goal, open space, generated families.

The footprints of the paper's Gazebo worlds ship in ``data/paper_worlds.json``.  The worlds have
no start or goal; the ones chosen here make the paper's behaviour show:

==================  ==========================  =================================================
name                world file                  start -> goal
==================  ==========================  =================================================
``corridor``        ``corrider.world``          line-abreast before the 3.47 m mouth, goal past
                                                the 1.18 m end (line -> triangle -> square)
``ten_corridor``    ``ten_corrider.world``      3.72 m -> 0.93 m: only the column passes the end
``obstacle_rich``   ``test_multi_obs.world``    x = 0 facing +x, as the authors' 4-robot spawn,
                                                across the 20 m x 15 m field
``narrowing``       ``test_formation_planning``  right room -> 1.1, 2.3, 4.0 m sections -> left room
``maze``            ``maze_like_map1.world``    across a 7 m x 7 m room with slanted walls
``open``            (none)                      free space, for formation transitions
==================  ==========================  =================================================

Generated families (:mod:`.generated`) are drawn from the reset seed.
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources

from .schema import Scenario, scenario_from_dict

__all__ = ["paper_world", "BUILTIN_SPECS", "builtin_scenario"]


@cache
def _worlds() -> dict:
    text = resources.files(__package__).joinpath("data/paper_worlds.json").read_text(encoding="utf-8")
    return json.loads(text)["worlds"]


def paper_world(world_file: str) -> list[dict]:
    """The obstacle list of one of the paper's world files (``"corrider.world"``...)."""
    try:
        return [dict(o) for o in _worlds()[world_file]["obstacles"]]
    except KeyError:
        raise KeyError(f"no paper world {world_file!r}; shipped: {sorted(_worlds())}") from None


#: name -> (world file or None, scenario fields without obstacles)
BUILTIN_SPECS: dict[str, tuple[str | None, dict]] = {
    "corridor": (
        "corrider.world",
        dict(
            description="the paper's 7.4 m funnel (free width 3.47 -> 1.18 m)",
            bounds=[[-6.0, -7.0], [15.0, 6.5]],
            team=dict(num_robots=4, start=[-0.6, -0.25], heading_deg=0.0, formation="line"),
            goal=[11.6, -0.27],
            max_cycles=1500,
        ),
    ),
    "ten_corridor": (
        "ten_corrider.world",
        dict(
            description="the paper's 9.5 m funnel (free width 3.72 -> 0.93 m)",
            bounds=[[-7.0, -7.0], [15.0, 7.0]],
            team=dict(num_robots=4, start=[-1.5, 0.0], heading_deg=0.0, formation="line"),
            goal=[12.5, -0.11],
            max_cycles=2000,
        ),
    ),
    "obstacle_rich": (
        "test_multi_obs.world",
        dict(
            description="the paper's 20 m x 15 m obstacle-rich field",
            bounds=[[-7.0, -12.5], [28.0, 14.0]],
            team=dict(num_robots=4, start=[0.0, -0.4], heading_deg=0.0, formation="line"),
            goal=[25.0, 0.0],
            max_cycles=4000,
        ),
    ),
    "narrowing": (
        "test_formation_planning.world",
        dict(
            description="rooms joined by 4.0, 2.3 and 1.1 m sections",
            bounds=[[-21.0, -11.0], [18.0, 11.0]],
            team=dict(num_robots=4, start=[12.0, 0.0], heading_deg=180.0, formation="line"),
            goal=[-16.0, 0.0],
            max_cycles=4000,
        ),
    ),
    "maze": (
        "maze_like_map1.world",
        dict(
            description="a 7 m x 7 m maze-like room with slanted walls",
            bounds=[[-6.0, -1.0], [2.0, 7.0]],
            team=dict(num_robots=4, start=[-1.6, 0.6], heading_deg=90.0, formation="square"),
            goal=[-3.2, 5.9],
            max_cycles=2500,
        ),
    ),
    "open": (
        None,
        dict(
            description="open space without obstacles (formation transitions)",
            bounds=[[-12.0, -12.0], [32.0, 12.0]],
            team=dict(num_robots=4, start=[0.0, 0.0], heading_deg=0.0, formation="line"),
            goal=[20.0, 0.0],
            max_cycles=2000,
        ),
    ),
}


@cache
def builtin_scenario(name: str) -> Scenario:
    """One of the fixed built-in scenarios (validated once, then cached)."""
    world, spec = BUILTIN_SPECS[name]
    d = dict(spec, name=name, obstacles=paper_world(world) if world else [])
    return scenario_from_dict(d)
