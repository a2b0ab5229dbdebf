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

``random_maze``
    A ``cols x rows`` grid of square rooms (``room`` m) between a start hall and a goal hall.  A
    random depth-first spanning tree of the rooms decides which neighbours are joined, each pair
    by a door whose free width is drawn from ``[min_width, max_door]``: every room is reachable,
    the route turns by 90 degrees from door to door and the branches off it are dead ends.
    Where the route turns back round a grid vertex (a U-turn; the tree is redrawn up to 8 times
    until it has one), the doors are placed so that the route runs along a wall, past its free
    end and back: a hairpin.  Short stubs from the middle of solid room sides make side pockets;
    they leave at least ``min_width`` beside them and beyond their end, so the passage is at
    least ``min_width`` wide everywhere along the route.

``random_funnel``
    An arena split by a cross wall with a funnel in it: two walls converging over ``length`` m
    from the mouth (free width drawn from ``mouth``) to a neck whose free width is drawn
    uniformly from ``neck`` (default 0.45-1.3 m: the column, 0.21 m wide, passes them all; two
    robots abreast at the formation gap, 1.01 m across, only the widest).  A few boxes and cylinders before and after the funnel keep at
    least ``gap`` m (more than the widest neck) from each other and from the walls, so the neck
    stays the narrowest place on the way and the only way through.  The whole world is rotated
    by a random angle.

The narrow passages of the last two sit on cell centres of the guidance planner's 0.1 m grid,
which blocks cells closer than 0.205 m (robot radius 0.105 m + margin 0.1 m) to an obstacle: a
door or a neck only a little wider than 0.41 m then still has a free row of cells through it.
A neck is not always planned through at any angle, though: one of 0.45 m only within about 18
degrees of a grid axis, one of 0.54 m or more at every angle.  So when the planner finds no path
the funnel's angle is moved toward the nearest axis in 2 degree steps until it does (about one
draw in thirty with the default ``neck``).

All of them produce a plain :class:`~deform_env.scenarios.schema.Scenario`, so a drawn world can
be saved with :meth:`Scenario.to_dict` and reloaded as a file.
"""

from __future__ import annotations

import numpy as np

from ..formations import DEFAULT_GAP
from ..geometry import ObstacleSet
from ..guidance import GuidanceConfig, OccupancyGrid, PathNotFound, plan_path
from .schema import Box, Cylinder, Scenario, TeamStart, Wall

__all__ = ["random_corridor", "random_forest", "random_maze", "random_funnel", "GENERATORS"]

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


# ---------------------------------------------------------------------------------------------
# random_maze and random_funnel

#: the guidance grid's cell size and its robot inflation (GuidanceConfig defaults, robot radius
#: 0.105 m + margin 0.1 m), m: the maze and the funnel put their narrow passages on cell
#: centres of that grid (see the module docstring)
_RES = GuidanceConfig().resolution
_INFLATION = 0.105 + GuidanceConfig().margin


def _snap(u: float, origin: float, lo: float, hi: float) -> float:
    """The guidance-grid cell centre ``origin + (k + 0.5) * _RES`` nearest to ``u`` within
    ``[lo, hi]`` (m); ``u`` itself if no cell centre lies in that interval."""
    k = np.arange(np.ceil((lo - origin) / _RES - 0.5), np.floor((hi - origin) / _RES - 0.5) + 1)
    if len(k) == 0:
        return float(u)
    c = origin + (k + 0.5) * _RES
    return float(c[np.argmin(np.abs(c - u))])


def _plannable(sc: Scenario) -> bool:
    """Whether the env's guidance planner (default config, robot radius 0.105 m) finds a path
    from ``team.start`` to ``goal``."""
    world = ObstacleSet.from_obstacles(list(sc.obstacles), np.asarray(sc.bounds))
    cfg = GuidanceConfig()
    grid = OccupancyGrid.build(world, _INFLATION, cfg.resolution)
    try:
        plan_path(grid, np.asarray(sc.team.start), np.asarray(sc.goal), cfg)
    except PathNotFound:
        return False
    return True


def _merge(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Union of closed intervals, sorted (touching ones joined)."""
    out: list[list[float]] = []
    for a, b in sorted(intervals):
        if out and a <= out[-1][1] + 1e-9:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out if b - a > 1e-6]


_DIRS = ((1, 0), (-1, 0), (0, 1), (0, -1))


def _spanning_tree(rng: np.random.Generator, cols: int, rows: int, root: tuple[int, int]) -> dict:
    """A random depth-first spanning tree of the ``cols x rows`` room grid: ``{cell: parent}``."""
    parent: dict[tuple[int, int], tuple[int, int] | None] = {root: None}
    stack = [root]
    while stack:
        c = stack[-1]
        nbrs = [(c[0] + dx, c[1] + dy) for dx, dy in _DIRS]
        nbrs = [n for n in nbrs if 0 <= n[0] < cols and 0 <= n[1] < rows and n not in parent]
        if not nbrs:
            stack.pop()
            continue
        n = nbrs[int(rng.integers(len(nbrs)))]
        parent[n] = c
        stack.append(n)
    return parent


def _edge_vertices(e: tuple) -> tuple[tuple[int, int], tuple[int, int]]:
    """The two grid vertices (in room units) at the ends of the wall between two adjacent cells."""
    (i0, j0), (i1, j1) = e
    if j0 == j1:
        return (max(i0, i1), j0), (max(i0, i1), j0 + 1)
    return (i0, max(j0, j1)), (i0 + 1, max(j0, j1))


def _u_turns(path: list[tuple[int, int]]) -> list[int]:
    """Indices ``k`` where the path turns back: moves ``k`` and ``k + 2`` are opposite, move
    ``k + 1`` perpendicular (cells ``path[k..k+3]`` go round one grid vertex)."""
    d = [(b[0] - a[0], b[1] - a[1]) for a, b in zip(path[:-1], path[1:])]
    return [k for k in range(len(d) - 2) if d[k + 2] == (-d[k][0], -d[k][1]) and d[k + 1] != d[k]]


def random_maze(
    rng: np.random.Generator,
    num_robots: int = 4,
    min_width: float = 1.0,
    max_door: float = 1.6,
    room: float = 3.0,
    rows: int = 3,
    cols: int = 4,
    stub_prob: float = 0.4,
) -> Scenario:
    """Rooms joined by doors at least ``min_width`` (m) wide, with hairpins and dead ends.

    Args:
        rng: the reset's random generator.
        num_robots: team size; the halls are at least :func:`_team_radius` deep, m.
        min_width: narrowest door and passage, m (> 0.3; the default 1.0 m lets the column,
            0.21 m wide, through with room to spare, but not two robots abreast 0.8 m apart).
        max_door: widest door, m (>= ``min_width``; doors are never wider than ``room - 0.15``).
        room: room side, wall centre line to centre line, m (>= ``min_width + 0.15``).
        rows, cols: rooms across (y) and along (x, start hall west, goal hall east).
        stub_prob: chance that a room gets a dead-end stub (none when ``room / 2 - 0.15 <
            min_width``: the passage beside a stub would be narrower than ``min_width``).

    Raises:
        ValueError: an argument out of range, named in the message.
    """
    if not min_width > 0.3:
        raise ValueError(f"random_maze: min_width must be > 0.3 m, got {min_width}")
    if not max_door >= min_width:
        raise ValueError(f"random_maze: max_door must be >= min_width ({min_width} m), got {max_door}")
    if not room - _WALL_T >= min_width:
        raise ValueError(f"random_maze: room must be >= min_width + {_WALL_T} m (the wall), got {room}")
    for name, v in (("rows", rows), ("cols", cols)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"random_maze: {name} must be a positive integer, got {v!r}")
    if not 0.0 <= stub_prob <= 1.0:
        raise ValueError(f"random_maze: stub_prob must be in [0, 1], got {stub_prob}")
    t = _WALL_T
    rows, cols = int(rows), int(cols)
    w_grid, h_grid = cols * room, rows * room
    r_team = _team_radius(num_robots)
    hall = float(np.ceil(max(room, r_team) / _RES) * _RES)
    margin = 0.3
    origin = (-hall - margin, -margin)
    r_start, r_goal = int(rng.integers(rows)), int(rng.integers(rows))
    # a tree whose start-goal path turns back at least once (a few redraws, then whatever came)
    for _ in range(8):
        parent = _spanning_tree(rng, cols, rows, (0, r_start))
        path = [(cols - 1, r_goal)]
        while parent[path[-1]] is not None:
            path.append(parent[path[-1]])
        path.reverse()
        turns = _u_turns(path)
        if turns:
            break
    # an edge between two cells is keyed by the sorted cell pair
    def key(a: tuple[int, int], b: tuple[int, int]) -> tuple:
        return (a, b) if a < b else (b, a)

    tree = {key(c, p) for c, p in parent.items() if p is not None}
    # the doors: every tree edge, and the hall doors to the virtual cells (-1, r_start), (cols, r_goal)
    door_edges = sorted(tree) + [key((-1, r_start), (0, r_start)), key((cols - 1, r_goal), (cols, r_goal))]
    # a hairpin at each U-turn A-B-C-D round the grid vertex v (no two sharing an edge): the
    # A|D wall runs on along B|C up to a door at B|C's far end, so the path goes along that
    # wall, past its free end and back; the doors A|B and C|D sit next to v, against the wall
    end_at: dict[tuple, tuple[int, int]] = {}  # hairpin door edge -> the grid vertex it is against
    hairpins = []
    for k in turns:
        a, b, c, d = path[k : k + 4]
        v = (max(a[0], b[0], c[0], d[0]), max(a[1], b[1], c[1], d[1]))
        ab, bc, cd = key(a, b), key(b, c), key(c, d)
        if any(e in end_at for e in (ab, bc, cd)):
            continue
        far = next(q for q in _edge_vertices(bc) if q != v)
        end_at.update({ab: v, cd: v, bc: far})
        hairpins.append(k)
    hi_door = min(max_door, room - t)

    def edge_geometry(e: tuple) -> tuple[str, float, float, float]:
        """(``"v"`` or ``"h"``, line coordinate, edge start, edge end) of the wall between two cells."""
        (i0, j0), (i1, j1) = e
        if j0 == j1:  # side by side: a vertical wall at x = max(i) * room
            return "v", max(i0, i1) * room, j0 * room, (j0 + 1) * room
        return "h", max(j0, j1) * room, i0 * room, (i0 + 1) * room

    walls_on: dict[tuple[str, float], list[tuple[float, float]]] = {}

    def add(line: tuple[str, float], a: float, b: float) -> None:
        walls_on.setdefault(line, []).append((a, b))

    for e in door_edges:
        o, c, e0, e1 = edge_geometry(e)
        w = float(rng.uniform(min_width, hi_door))
        lo, hi = e0 + 0.5 * t + 0.5 * w, e1 - 0.5 * t - 0.5 * w  # the door's centre stays off the corners
        mid = float(rng.uniform(lo, hi))
        if e in end_at:  # a hairpin door, against one end of its edge
            q = end_at[e]
            at_e0 = abs((q[1] if o == "v" else q[0]) * room - e0) < 1e-9
            lo, hi = (lo, min(hi, lo + _RES)) if at_e0 else (max(lo, hi - _RES), hi)
            mid = lo if at_e0 else hi
        mid = _snap(mid, origin[1] if o == "v" else origin[0], lo, hi)
        add((o, c), e0, mid - 0.5 * w - 0.5 * t)
        add((o, c), mid + 0.5 * w + 0.5 * t, e1)
    # every other edge between two cells (and the maze's west and east sides) is a full wall
    for i in range(cols + 1):
        for j in range(rows):
            e = key((i - 1, j), (i, j))
            if e not in tree and e not in door_edges:
                add(("v", i * room), j * room, (j + 1) * room)
    for j in range(1, rows):
        for i in range(cols):
            e = key((i, j - 1), (i, j))
            if e not in tree:
                add(("h", j * room), i * room, (i + 1) * room)
    # the outer walls: south and north over halls and maze, west and east closing the halls
    add(("h", 0.0), -hall, w_grid + hall)
    add(("h", h_grid), -hall, w_grid + hall)
    add(("v", -hall), 0.0, h_grid)
    add(("v", w_grid + hall), 0.0, h_grid)
    walls = []
    for (o, c), ivs in sorted(walls_on.items()):
        for a, b in _merge(ivs):
            p, q = ((c, a), (c, b)) if o == "v" else ((a, c), (b, c))
            walls.append(Wall((float(p[0]), float(p[1])), (float(q[0]), float(q[1])), t))
    # dead-end stubs: a short wall from the middle of a solid side of a room, leaving the
    # passage beside it (room / 2 - wall) and beyond its end at least min_width wide
    stub_max = room - t - min_width - 0.1
    if room / 2 - t >= min_width and stub_max > 0.3 * room:
        for i in range(cols):
            for j in range(rows):
                if rng.random() >= stub_prob:
                    continue
                sides = [(dx, dy) for dx, dy in _DIRS if key((i, j), (i + dx, j + dy)) not in tree]
                sides = [s for s in sides if key((i, j), (i + s[0], j + s[1])) not in door_edges]
                if not sides:
                    continue
                dx, dy = sides[int(rng.integers(len(sides)))]
                length = float(rng.uniform(0.3 * room, stub_max))
                cx, cy = (i + 0.5) * room, (j + 0.5) * room
                a = (cx + dx * 0.5 * room, cy + dy * 0.5 * room)
                b = (a[0] - dx * length, a[1] - dy * length)
                walls.append(Wall((float(a[0]), float(a[1])), (float(b[0]), float(b[1])), t))
    length_est = room * (len(path) + 1) + hall
    return Scenario(
        "random_maze",
        ((origin[0], origin[1]), (w_grid + hall + margin, h_grid + margin)),
        tuple(walls),
        TeamStart(num_robots, (-0.5 * hall, 0.5 * h_grid), 0.0, "line"),
        (w_grid + 0.5 * hall, 0.5 * h_grid),
        max_cycles=int(10 * (length_est + 10) / 0.1),
        description=f"generated maze of {cols} x {rows} rooms of {room} m, doors >= {min_width} m, "
        f"{len(hairpins)} hairpin(s)",
    )


def _rotation(theta_deg: float) -> np.ndarray:
    th = np.radians(theta_deg)
    return np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])


def _rotated(obstacles: list, theta_deg: float) -> list:
    """The obstacles rotated by ``theta_deg`` (degrees) about the origin."""
    rot = _rotation(theta_deg)

    def r(p: tuple[float, float]) -> tuple[float, float]:
        q = rot @ np.asarray(p, float)
        return (float(q[0]), float(q[1]))

    out: list = []
    for o in obstacles:
        if o.kind == "wall":
            out.append(Wall(r(o.a), r(o.b), o.thickness))
        elif o.kind == "box":
            out.append(Box(r(o.center), o.size, float((o.yaw_deg + theta_deg) % 360.0)))
        else:
            out.append(Cylinder(r(o.center), o.radius))
    return out


def _toward_axis(theta: float, step: float = 2.0) -> list[float]:
    """``theta`` (degrees), then angles moved toward the nearest multiple of 90 deg in ``step``
    increments, ending on it."""
    axis = 90.0 * round(theta / 90.0)
    n = int(np.ceil(abs(theta - axis) / step))
    return [float(axis + (theta - axis) * (1.0 - k / n)) for k in range(n)] + [float(axis % 360.0)]


def _segment_distance(p: np.ndarray, segs: np.ndarray) -> float:
    """Distance (m) from ``p`` to the nearest of the segments ``segs (S, 2, 2)``."""
    a, ab = segs[:, 0], segs[:, 1] - segs[:, 0]
    u = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18), 0.0, 1.0)
    return float(np.min(np.linalg.norm(p - (a + u[:, None] * ab), axis=1)))


def random_funnel(
    rng: np.random.Generator,
    num_robots: int = 4,
    neck: tuple[float, float] = (0.45, 1.3),
    mouth: tuple[float, float] = (2.4, 4.0),
    length: tuple[float, float] = (3.0, 6.0),
    width: float = 9.0,
    before: float = 7.0,
    after: float = 7.0,
    obstacles: tuple[int, int] = (2, 4),
    gap: float = 1.6,
) -> Scenario:
    """A funnel at a random angle, neck width drawn from ``neck`` (m), obstacles before and after.

    Args:
        rng: the reset's random generator.
        num_robots: team size; obstacles keep :func:`_team_radius` from the start and the goal, m.
        neck: range of the neck's free width, m (``0.3 < lo <= hi``).
        mouth: range of the mouth's free width, m (wider than ``neck[1]``).
        length: range of the funnel's length from mouth to neck, m.
        width: arena width, m (>= ``mouth[1] + 2``).
        before: start to mouth, m; after: neck to the far wall, m (the goal is 2 m before it).
        obstacles: ``(lo, hi)`` boxes and cylinders tried on each side (fewer when they do not
            fit, e.g. for a large team).
        gap: least free gap between an added obstacle and anything else, m (> ``neck[1]``).

    Raises:
        ValueError: an argument out of range, named in the message.
    """
    try:
        lo, hi = (float(v) for v in neck)
    except (TypeError, ValueError):
        raise ValueError(f"random_funnel: neck must be (lo, hi) in m, got {neck!r}") from None
    if not 0.3 < lo <= hi:
        raise ValueError(f"random_funnel: neck must be (lo, hi) with 0.3 < lo <= hi (m), got {neck}")
    if not hi < min(mouth):
        raise ValueError(f"random_funnel: mouth must be wider than the widest neck ({hi} m), got {mouth}")
    if not 0.0 < length[0] <= length[1]:
        raise ValueError(f"random_funnel: length must be (lo, hi) with 0 < lo <= hi (m), got {length}")
    if not gap > hi:
        raise ValueError(f"random_funnel: gap must exceed the widest neck ({hi} m) so that the neck stays the narrowest, got {gap}")
    if not width >= max(mouth) + 2.0:
        raise ValueError(f"random_funnel: width must be >= the widest mouth + 2 m, got {width}")
    if not (0 <= obstacles[0] <= obstacles[1]):
        raise ValueError(f"random_funnel: obstacles must be (lo, hi) counts with 0 <= lo <= hi, got {obstacles}")
    if not (before > 2.0 and after > 2.0):
        raise ValueError(f"random_funnel: before and after must be > 2 m, got {before}, {after}")
    t = _WALL_T
    r_team = _team_radius(num_robots)
    n_w = float(rng.uniform(lo, hi))
    m_w = float(rng.uniform(*mouth))
    f_len = float(rng.uniform(*length))
    half = 0.5 * width
    yc = float(rng.uniform(-1.0, 1.0)) * max(0.0, half - 0.5 * m_w - 1.0)
    back = 2.5
    x_mouth, x_neck = before, before + f_len
    x_far = x_neck + after
    goal = (x_far - 2.0, float(rng.uniform(-1.0, 1.0)) * max(0.0, half - 2.0))
    mh, nh = 0.5 * m_w + 0.5 * t, 0.5 * n_w + 0.5 * t  # wall centre lines: free widths m_w, n_w
    walls = [
        Wall((-back, -half), (x_far, -half), t),
        Wall((x_far, -half), (x_far, half), t),
        Wall((x_far, half), (-back, half), t),
        Wall((-back, half), (-back, -half), t),
        Wall((x_mouth, half), (x_mouth, yc + mh), t),
        Wall((x_mouth, -half), (x_mouth, yc - mh), t),
        Wall((x_mouth, yc + mh), (x_neck, yc + nh), t),
        Wall((x_mouth, yc - mh), (x_neck, yc - nh), t),
    ]
    segs = np.array([[w.a, w.b] for w in walls])
    placed: list = []
    reach_of: list[tuple[np.ndarray, float]] = []
    start = np.zeros(2)
    for x0, x1 in ((-back, x_mouth), (x_neck, x_far)):
        count = int(rng.integers(obstacles[0], obstacles[1] + 1))
        done = 0
        for _ in range(40 * max(count, 1)):
            if done >= count:
                break
            if rng.random() < 0.5:
                r = float(rng.uniform(0.2, 0.5))
                size, reach = (r,), r
            else:
                s = rng.uniform(0.4, 1.2, 2)
                size, reach = (float(s[0]), float(s[1]), float(rng.uniform(0.0, 90.0))), 0.5 * float(np.hypot(*s))
            c = rng.uniform([x0 + reach + gap, -half], [x1 - reach - gap, half]) if x1 - x0 > 2 * (reach + gap) else None
            if c is None:
                continue
            if _segment_distance(c, segs) < reach + 0.5 * t + gap:
                continue
            if any(np.linalg.norm(c - q) < reach + rq + gap for q, rq in reach_of):
                continue
            if np.linalg.norm(c - start) < r_team + reach or np.linalg.norm(c - np.asarray(goal)) < r_team + reach:
                continue
            cc = (float(c[0]), float(c[1]))
            placed.append(Cylinder(cc, size[0]) if len(size) == 1 else Box(cc, (size[0], size[1]), size[2]))
            reach_of.append((c, reach))
            done += 1
    local = walls + placed
    theta0 = float(rng.uniform(0.0, 360.0))
    corners = np.array([[-back, -half], [x_far, -half], [x_far, half], [-back, half]])
    for theta in _toward_axis(theta0):
        rot = _rotation(theta)
        cw = corners @ rot.T
        lo_xy = cw.min(axis=0) - 0.5 * t - 0.3
        hi_xy = cw.max(axis=0) + 0.5 * t + 0.3
        # the grid origin chosen so that a guidance-grid cell centre sits at the neck's middle
        q = rot @ np.array([x_neck, yc])
        origin = q - (np.ceil((q - lo_xy) / _RES - 0.5) + 0.5) * _RES
        g = rot @ np.asarray(goal)
        sc = Scenario(
            "random_funnel",
            ((float(origin[0]), float(origin[1])), (float(hi_xy[0]), float(hi_xy[1]))),
            tuple(_rotated(local, theta)),
            TeamStart(num_robots, (0.0, 0.0), float(theta), "line"),
            (float(g[0]), float(g[1])),
            max_cycles=int(10 * (x_far + back + 10) / 0.1),
            description=f"generated funnel at {theta:.1f} deg, mouth {m_w:.3f} m, neck {n_w:.3f} m",
        )
        if _plannable(sc):
            break
    return sc


GENERATORS = {
    "random_corridor": random_corridor,
    "random_forest": random_forest,
    "random_maze": random_maze,
    "random_funnel": random_funnel,
}
