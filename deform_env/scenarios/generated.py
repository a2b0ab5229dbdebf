"""Generated scenario families, drawn from the reset seed.

``random_corridor``
    A corridor along +x between two polyline walls.  Every ``section`` metres the free width is
    drawn from ``[min_width, max_width]`` and the centre line shifts by at most ``wiggle``; the
    walls are straight in between, so the free width (measured across the corridor) never drops
    below ``min_width`` — the guaranteed passage.  The team starts in the open before the mouth.

``random_forest``
    Boxes and cylinders scattered over a field.  A smooth random channel from start to goal,
    ``min_width`` wide, is kept free of obstacles — the guaranteed passage — and discs around the
    start and the goal are kept free for the team.

Both produce a plain :class:`~deform_env.scenarios.schema.Scenario`, so a drawn world can be
saved with :meth:`Scenario.to_dict` and reloaded as a file.
"""

from __future__ import annotations

import numpy as np

from ..formations import DEFAULT_GAP
from .schema import Box, Cylinder, Scenario, TeamStart, Wall

__all__ = ["random_corridor", "random_forest", "GENERATORS"]

_WALL_T = 0.15


def _team_radius(num_robots: int) -> float:
    """Half the width of the widest (line-abreast) formation, plus a margin."""
    return 0.5 * (num_robots - 1) * DEFAULT_GAP + 0.6


def random_corridor(
    rng: np.random.Generator,
    num_robots: int = 4,
    min_width: float = 1.0,
    max_width: float = 3.6,
    length: float = 18.0,
    section: float = 3.0,
    wiggle: float = 0.5,
) -> Scenario:
    """A corridor whose free width varies in ``[min_width, max_width]`` (m)."""
    if not 0.3 < min_width <= max_width:
        raise ValueError(f"need 0.3 < min_width <= max_width, got {min_width}, {max_width}")
    n_sec = max(2, int(round(length / section)))
    xs = np.linspace(0.0, length, n_sec + 1)
    dx = xs[1] - xs[0]
    centre = np.cumsum(np.concatenate([[0.0], rng.uniform(-wiggle, wiggle, n_sec)]))
    widths = rng.uniform(min_width, max_width, n_sec + 1)
    widths[int(rng.integers(1, n_sec + 1))] = min_width  # the narrowest point is really there
    # vertical gap so that the gap measured across (perpendicular) is at least the width
    slope = np.max(np.abs(np.diff(centre))) / dx + np.max(np.abs(np.diff(widths))) / (2 * dx)
    stretch = np.sqrt(1.0 + slope**2)
    half = 0.5 * widths * stretch + 0.5 * _WALL_T
    walls = []
    for side in (1.0, -1.0):
        ys = centre + side * half
        for k in range(n_sec):
            walls.append(Wall((float(xs[k]), float(ys[k])), (float(xs[k + 1]), float(ys[k + 1])), _WALL_T))
    r_team = _team_radius(num_robots)
    y_span = max(r_team + 1.0, float(np.max(np.abs(centre) + half)) + 1.0)
    bounds = ((-r_team - 4.0, -y_span), (length + 5.0, y_span))
    team = TeamStart(num_robots, (-1.5, float(centre[0])), 0.0, "line")
    return Scenario(
        "random_corridor",
        bounds,
        tuple(walls),
        team,
        (length + 2.5, float(centre[-1])),
        max_cycles=int(10 * (length + 10) / 0.1),
        description=f"generated corridor, free width {min_width}-{max_width} m",
    )


def random_forest(
    rng: np.random.Generator,
    num_robots: int = 4,
    min_width: float = 1.2,
    size: tuple[float, float] = (24.0, 14.0),
    density: float = 0.09,
) -> Scenario:
    """A field of boxes and cylinders with a free channel ``min_width`` (m) wide."""
    lx, ly = size
    r_team = _team_radius(num_robots)
    start = np.array([0.0, 0.0])
    goal = np.array([lx, 0.0])
    # a smooth channel centre line: a few random knots, linearly interpolated
    knots_x = np.linspace(0.0, lx, 6)
    knots_y = np.concatenate([[0.0], rng.uniform(-0.3 * ly, 0.3 * ly, 4), [0.0]])
    cx = np.linspace(0.0, lx, 200)
    channel = np.stack([cx, np.interp(cx, knots_x, knots_y)], 1)
    count = int(density * lx * ly)
    obstacles: list = []
    for _ in range(count * 4):
        if len(obstacles) >= count:
            break
        c = rng.uniform([2.0, -0.5 * ly], [lx - 2.0, 0.5 * ly])
        if rng.random() < 0.5:
            r = float(rng.uniform(0.2, 0.6))
            ob, reach = Cylinder((float(c[0]), float(c[1])), r), r
        else:
            s = rng.uniform(0.4, 1.2, 2)
            yaw = float(rng.uniform(0.0, 90.0))
            ob, reach = Box((float(c[0]), float(c[1])), (float(s[0]), float(s[1])), yaw), 0.5 * float(np.hypot(*s))
        if np.min(np.linalg.norm(channel - c, axis=1)) < 0.5 * min_width + reach:
            continue
        if np.linalg.norm(c - start) < r_team + reach or np.linalg.norm(c - goal) < r_team + reach:
            continue
        obstacles.append(ob)
    m = r_team + 2.0
    bounds = ((-m, -0.5 * ly - 2.0), (lx + m, 0.5 * ly + 2.0))
    bounds = ((bounds[0][0], min(bounds[0][1], -m)), (bounds[1][0], max(bounds[1][1], m)))
    return Scenario(
        "random_forest",
        bounds,
        tuple(obstacles),
        TeamStart(num_robots, (float(start[0]), float(start[1])), 0.0, "line"),
        (float(goal[0]), float(goal[1])),
        max_cycles=int(10 * (lx + 20) / 0.1),
        description=f"generated obstacle field with a {min_width} m channel",
    )


GENERATORS = {"random_corridor": random_corridor, "random_forest": random_forest}
