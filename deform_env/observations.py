"""Per-robot observation vectors: layout, construction and decoding.

Each robot ``robot_i`` of an N-robot team observes one float32 vector, the concatenation of:

================  ==========  ==================================================================
field             size        content (SI units; world frame unless said otherwise)
================  ==========  ==================================================================
``pose``          3           own x, y (m) and heading (rad, in [-pi, pi)) — odometry, as the
                              paper's motion capture gives
``velocity``      2           own forward speed v (m/s) and turn rate w (rad/s), measured over
                              the last control period
``teammates``     5 (N - 1)   for every other robot, in agent order skipping ``robot_i``:
                              x, y, heading, v, w — the team broadcast the paper assumes
``lookahead``     2           the guidance-path look-ahead point of this robot (x, y)
``goal``          2           the team goal (x, y)
``lookahead_rel`` 2           look-ahead point in the robot's body frame (forward, left), m
``goal_rel``      2           goal in the body frame, m
``lidar``         L           lidar ranges (m), ray k at heading + k * 360/L deg
``depth``         D           depth-camera ranges (m), from the right FOV edge to the left
================  ==========  ==================================================================

Nothing is normalised, so everything a controller needs is recoverable exactly (to float32
precision): ray ``k`` of robot ``i`` hits at ``p_i + r_k (cos(th_i + a_k), sin(th_i + a_k))``
with the offsets ``a_k`` of :class:`~deform_env.spec.TeamSpec`.  A reading equal to the
sensor's ``range_max`` is "no return".

Bounds are finite: positions within +-``POSITION_LIMIT`` m, speeds within +-``SPEED_LIMIT`` m/s,
turn rates within +-``TURN_LIMIT`` rad/s, ranges within each sensor's ``[range_min, range_max]``.
A value outside is clipped and counted (``infos[agent]["obs_clipped"]``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
from gymnasium import spaces

__all__ = ["ObservationLayout", "POSITION_LIMIT", "SPEED_LIMIT", "TURN_LIMIT"]

POSITION_LIMIT = 1000.0
SPEED_LIMIT = 2.0
TURN_LIMIT = 40.0  # > pi / dt, so a wrapped heading change per 0.1 s always fits
TEAMMATE_FIELDS = ("x", "y", "heading", "v", "w")


@dataclass(frozen=True)
class ObservationLayout:
    """Where each field sits in a robot's observation vector.

    Attributes:
        num_robots: N.
        lidar_rays: L (0 if the lidar is off).
        depth_rays: D (0 if the camera is off).
        lidar_range: ``(range_min, range_max)`` of the lidar, m.
        depth_range: ``(range_min, range_max)`` of the camera, m.
    """

    num_robots: int
    lidar_rays: int
    depth_rays: int
    lidar_range: tuple[float, float] = (0.12, 3.5)
    depth_range: tuple[float, float] = (0.2, 4.5)

    @property
    def sizes(self) -> dict[str, int]:
        return {
            "pose": 3,
            "velocity": 2,
            "teammates": 5 * (self.num_robots - 1),
            "lookahead": 2,
            "goal": 2,
            "lookahead_rel": 2,
            "goal_rel": 2,
            "lidar": self.lidar_rays,
            "depth": self.depth_rays,
        }

    @property
    def slices(self) -> dict[str, slice]:
        out, k = {}, 0
        for name, n in self.sizes.items():
            out[name] = slice(k, k + n)
            k += n
        return out

    @property
    def size(self) -> int:
        return sum(self.sizes.values())

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.empty(self.size, np.float32)
        hi = np.empty(self.size, np.float32)
        s = self.slices

        def put(name: str, low: np.ndarray | float, high: np.ndarray | float) -> None:
            lo[s[name]], hi[s[name]] = low, high

        pose = np.array([POSITION_LIMIT, POSITION_LIMIT, np.pi], np.float32)
        put("pose", -pose, pose)
        put("velocity", -np.array([SPEED_LIMIT, TURN_LIMIT]), np.array([SPEED_LIMIT, TURN_LIMIT]))
        mate = np.tile(np.array([POSITION_LIMIT, POSITION_LIMIT, np.pi, SPEED_LIMIT, TURN_LIMIT], np.float32), self.num_robots - 1)
        put("teammates", -mate, mate)
        for name in ("lookahead", "goal"):
            put(name, -POSITION_LIMIT, POSITION_LIMIT)
        for name in ("lookahead_rel", "goal_rel"):
            put(name, -2 * POSITION_LIMIT, 2 * POSITION_LIMIT)
        put("lidar", self.lidar_range[0], self.lidar_range[1])
        put("depth", self.depth_range[0], self.depth_range[1])
        return lo, hi

    def space(self) -> spaces.Box:
        lo, hi = self.bounds()
        return spaces.Box(lo, hi, dtype=np.float32)

    def build(
        self,
        positions: np.ndarray,
        headings: np.ndarray,
        velocities: np.ndarray,
        lookahead: np.ndarray,
        goal: np.ndarray,
        lidar: np.ndarray | None,
        depth: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """All robots' observations.

        Args:
            positions: ``(N, 2)``; headings: ``(N,)``; velocities: ``(N, 2)`` (v, w);
            lookahead: ``(N, 2)``; goal: ``(2,)``; lidar: ``(N, L)``; depth: ``(N, D)``.

        Returns:
            ``(obs (N, size) float32, clipped (N,) number of values clipped per robot)``.
        """
        _, lo, hi, _ = self._cache()
        n = self.num_robots
        lid = np.zeros((n, 0)) if lidar is None or not self.lidar_rays else np.ascontiguousarray(lidar, dtype=np.float64)
        dep = np.zeros((n, 0)) if depth is None or not self.depth_rays else np.ascontiguousarray(depth, dtype=np.float64)
        return _build(
            np.ascontiguousarray(positions, dtype=np.float64),
            np.ascontiguousarray(headings, dtype=np.float64),
            np.ascontiguousarray(velocities, dtype=np.float64),
            np.ascontiguousarray(lookahead, dtype=np.float64),
            np.asarray(goal, dtype=np.float64),
            lid,
            dep,
            lo,
            hi,
        )

    def _cache(self) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
        """Slices, bounds and the teammate index table, computed once per layout."""
        c = self.__dict__.get("_cached")
        if c is None:
            n = self.num_robots
            others = np.array([[j for j in range(n) if j != i] for i in range(n)], np.int64).reshape(n, n - 1)
            c = (self.slices, *self.bounds(), others)
            object.__setattr__(self, "_cached", c)
        return c

    def decode(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Named fields of one observation ``(size,)`` or a batch ``(..., size)``.

        ``teammates`` is returned as ``(..., N - 1, 5)`` with columns x, y, heading, v, w.
        """
        if isinstance(obs, dict):
            raise ValueError("decode takes one robot's observation vector (e.g. obs['robot_0']) or an array of them, "
                             "not the dict of every agent's")
        o = np.asarray(obs)
        if o.ndim == 0 or o.shape[-1] != self.size:
            raise ValueError(f"observation has {o.shape[-1] if o.ndim else 0} values, the layout expects {self.size}")
        out = {name: o[..., sl] for name, sl in self.slices.items()}
        out["teammates"] = out["teammates"].reshape(*o.shape[:-1], self.num_robots - 1, 5)
        return out

    def table(self) -> str:
        """The layout as a Markdown table (for docs and ``repr``)."""
        rows = ["| field | slice | size |", "|---|---|---|"]
        for name, sl in self.slices.items():
            rows.append(f"| `{name}` | {sl.start}:{sl.stop} | {sl.stop - sl.start} |")
        return "\n".join(rows)


@nb.njit(cache=True)
def _build(p, h, vel, look, goal, lidar, depth, lo, hi):  # pragma: no cover - compiled
    n = p.shape[0]
    size = lo.shape[0]
    obs = np.empty((n, size), np.float32)
    clipped = np.zeros(n, np.int64)
    _build_into(p, h, vel, look, goal, lidar, depth, lo, hi, obs, clipped, np.empty(size))
    return obs, clipped


@nb.njit(cache=True, _nrt=False)
def _build_into(p, h, vel, look, goal, lidar, depth, lo, hi, obs, clipped, row):  # pragma: no cover - compiled
    """:func:`_build` into ``obs (N, size)`` float32 and ``clipped (N,)``; ``row``: a
    ``(size,)`` float64 work array."""
    n = p.shape[0]
    size = lo.shape[0]
    for i in range(n):
        row[0], row[1], row[2], row[3], row[4] = p[i, 0], p[i, 1], h[i], vel[i, 0], vel[i, 1]
        k = 5
        for j in range(n):
            if j != i:
                row[k], row[k + 1], row[k + 2], row[k + 3], row[k + 4] = p[j, 0], p[j, 1], h[j], vel[j, 0], vel[j, 1]
                k += 5
        row[k], row[k + 1], row[k + 2], row[k + 3] = look[i, 0], look[i, 1], goal[0], goal[1]
        c, s = np.cos(h[i]), np.sin(h[i])
        dx, dy = look[i, 0] - p[i, 0], look[i, 1] - p[i, 1]
        row[k + 4], row[k + 5] = c * dx + s * dy, -s * dx + c * dy
        dx, dy = goal[0] - p[i, 0], goal[1] - p[i, 1]
        row[k + 6], row[k + 7] = c * dx + s * dy, -s * dx + c * dy
        k += 8
        for m in range(lidar.shape[1]):
            row[k] = lidar[i, m]
            k += 1
        for m in range(depth.shape[1]):
            row[k] = depth[i, m]
            k += 1
        # clipped to the bounds, as selects without branches (a NaN stays, uncounted)
        out = obs[i]
        count = 0
        for m in range(size):
            x = np.float32(row[m])
            below, above = x < lo[m], x > hi[m]
            count += below | above
            out[m] = lo[m] if below else (hi[m] if above else x)
        clipped[i] = count
