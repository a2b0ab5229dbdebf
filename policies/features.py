"""The learner's input: an ego-centric, scaled view of one robot's observation vector.

The env's observations are unscaled SI values in the world frame (exact to decode, poor to
learn from: a policy would have to learn the world's coordinates).  ``ego_features`` maps a
robot's observation to ``feature_size(layout)`` float32 values, all of order one:

===================  ======  ================================================================
block                size    value
===================  ======  ================================================================
velocity             2       ``v / v_max``, ``w / w_max``
teammates            5(N-1)  per teammate (in ``teammates_of`` order): position in the robot's
                             frame / 3 m, cos and sin of the relative heading, ``v / v_max``
look-ahead           2       the look-ahead point in the robot's frame / look-ahead distance
goal                 3       unit direction to the goal in the robot's frame, ``min(d, 5) / 5``
lidar                L       ranges / range_max
depth                D       ranges / range_max
index                N       one-hot robot index (parameter sharing with slot identity)
===================  ======  ================================================================

Two feature maps share this layout (the same size, so every network takes either):

* ``"ego-v1"`` (:func:`ego_features`): a function of the observation alone;
* ``"ego-v2"`` (:class:`WayFeatures`): the look-ahead block holds the robot's *way* to its
  look-ahead point instead of the point itself — the point when the straight line to it is
  clear of every obstacle the team sees this step, else the first corner of a short grid path
  around them (the expert's planner, :class:`deform_policies.deform.recovery.LocalPlanner`,
  on every robot's lidar and depth-camera hits).  A robot whose look-ahead point lies behind a
  wall corner is then pointed round the corner, not at the wall.  It costs a grid plan per
  blocked robot per step.

Every map is used the same way, as a per-episode object (:class:`FeatureMap`): made for the
episode's team, ``reset()`` at its start, called once per team step (a map may keep state
between the steps of an episode; ego-v1 and ego-v2 keep none).

The same maps serve training (the VecEnv adapters), imitation and the ``sb3:`` policy loader,
so a saved model always sees the features it was trained on: a model's ``.json`` sidecar names
its feature map (``"features": "ego-v2"``) and the loader builds that map (and refuses a name
it does not know).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from deform_env.spec import TeamSpec

__all__ = ["FEATURES", "FEATURE_MAPS", "feature_size", "ego_features", "FeatureMap", "WayFeatures", "feature_map", "episode_features"]

#: the default feature map of ``deform train`` (bump a map's name whenever what it computes changes)
FEATURES = "ego-v1"

#: the feature maps a model may name in its sidecar
FEATURE_MAPS = ("ego-v1", "ego-v2")

#: the way's block is clipped to this norm (in look-ahead distances): a far corner reads as far
_WAY_CLIP = 2.0


def feature_size(spec: TeamSpec) -> int:
    """Length of one robot's feature vector."""
    n = spec.num_robots
    return 2 + 5 * (n - 1) + 2 + 3 + spec.layout.lidar_rays + spec.layout.depth_rays + n


def ego_features(spec: TeamSpec, observations: np.ndarray, index: np.ndarray | None = None) -> np.ndarray:
    """Features ``(B, F)`` float32 of observation vectors ``(B, obs_size)`` (the table above).

    The cosines and sines are NumPy's (of the headings and of the teammates' relative headings);
    the rest is assembled in one compiled call (:func:`_assemble`) of the same float64
    operations in the same order as the NumPy formula it replaced, so every value is the same,
    bit for bit (``tests/test_features.py`` holds the formula and checks it).

    Args:
        spec: the team spec (layout, limits, sensor ranges).
        observations: rows of robots' observations.
        index: ``(B,)`` robot index of each row (default: row i is robot i).
    """
    obs = np.atleast_2d(np.asarray(observations, np.float64))
    lay, n = spec.layout, spec.num_robots
    if obs.ndim != 2 or obs.shape[1] != lay.size:
        raise ValueError(f"observations must be (B, {lay.size}) robot observation vectors, got shape {np.shape(observations)}")
    b = len(obs)
    idx = np.arange(b) % n if index is None else np.asarray(index, np.int64).reshape(-1)
    if idx.shape != (b,) or (b and (idx.min() < 0 or idx.max() >= n)):
        raise ValueError(f"index must hold {b} robot indices in [0, {n}), got {np.asarray(index).tolist()}")
    sl = lay.slices
    th = obs[:, sl["pose"].start + 2]
    mate_h = obs[:, sl["teammates"]].reshape(b, n - 1, 5)[..., 2] - th[:, None]
    return _assemble(
        obs, np.ascontiguousarray(idx), np.cos(th), np.sin(th), np.cos(mate_h), np.sin(mate_h), n,
        np.array([sl[k].start for k in _FIELDS], np.int64), lay.lidar_rays, lay.depth_rays,
        float(spec.v_max), float(spec.w_max), max(spec.lookahead, 1e-6), float(spec.lidar.range_max), float(spec.depth.range_max),
    )


#: the observation fields :func:`_assemble` reads, in the order of its ``starts``
_FIELDS = ("pose", "velocity", "teammates", "lookahead_rel", "goal_rel", "lidar", "depth")


@nb.njit(cache=True, error_model="numpy")
def _assemble(obs, idx, c, s, cm, sm, n, starts, n_lidar, n_depth, v_max, w_max, look_d, lidar_max, depth_max):  # pragma: no cover - compiled
    """The feature rows of :func:`ego_features` from observations ``(B, size)`` float64, robot
    indices ``(B,)``, ``c, s (B,)`` the cos and sin of the headings and ``cm, sm (B, N - 1)``
    of the teammates' headings less the robot's."""
    b = obs.shape[0]
    pose, vel, mates, look, goal, lid, dep = starts
    out = np.zeros((b, 2 + 5 * (n - 1) + 2 + 3 + n_lidar + n_depth + n), np.float32)
    for r in range(b):
        x, y = obs[r, pose], obs[r, pose + 1]
        out[r, 0] = obs[r, vel] / v_max
        out[r, 1] = obs[r, vel + 1] / w_max
        k = 2
        for j in range(n - 1):
            m = mates + 5 * j
            dx, dy = obs[r, m] - x, obs[r, m + 1] - y
            out[r, k] = (c[r] * dx + s[r] * dy) / 3.0
            out[r, k + 1] = (-s[r] * dx + c[r] * dy) / 3.0
            out[r, k + 2] = cm[r, j]
            out[r, k + 3] = sm[r, j]
            out[r, k + 4] = obs[r, m + 3] / v_max
            k += 5
        out[r, k] = obs[r, look] / look_d
        out[r, k + 1] = obs[r, look + 1] / look_d
        gx, gy = obs[r, goal], obs[r, goal + 1]
        gd = np.sqrt(gx * gx + gy * gy)
        # np.maximum(gd, 1e-6) and np.minimum(gd, 5.0), NaN included
        lo = gd if (gd != gd or gd > 1e-6) else 1e-6
        out[r, k + 2] = gx / lo
        out[r, k + 3] = gy / lo
        out[r, k + 4] = (gd if (gd != gd or gd < 5.0) else 5.0) / 5.0
        k += 5
        for q in range(n_lidar):
            out[r, k + q] = obs[r, lid + q] / lidar_max
        k += n_lidar
        for q in range(n_depth):
            out[r, k + q] = obs[r, dep + q] / depth_max
        k += n_depth
        out[r, k + idx[r]] = 1.0
    return out


class FeatureMap:
    """``ego-v1`` as a per-episode map (stateless): ``reset()``, then one call per team step.

    Args:
        spec: the team spec.
    """

    name = "ego-v1"

    def __init__(self, spec: TeamSpec) -> None:
        self.spec = spec

    def reset(self) -> None:
        """A new episode starts."""

    def __call__(self, observations: np.ndarray, index: np.ndarray | list[int]) -> np.ndarray:
        """Features ``(k, F)`` of one team step: the live robots' observations ``(k, obs_size)``
        in agent order and their robot indices ``(k,)``."""
        return ego_features(self.spec, observations, index)


class WayFeatures(FeatureMap):
    """``ego-v2``: :func:`ego_features` with the look-ahead block replaced by the robot's way to
    its look-ahead point (module docstring), in the robot's frame / look-ahead distance, clipped
    to norm 2.

    What the team sees: every robot's lidar and depth-camera hits of this step (lidar hits on a
    teammate's body, recognised from the broadcast positions, removed).  The way is planned as
    the expert plans its detours (``RecoveryConfig`` defaults: 0.13 m clearance, 0.16 m
    inflation, a 0.1 m grid, the grid spanning the robot and its point plus 1.5 m).
    Observation-only, like every policy; it keeps no memory between steps, but is built per
    episode (``reset()``) like any map, and counts the detours it gave (``detours``).

    Args:
        spec: the team spec.
        config: the planner's settings (default the expert's ``RecoveryConfig()``).
    """

    name = "ego-v2"

    def __init__(self, spec: TeamSpec, config=None) -> None:
        from .deform.config import RecoveryConfig
        from .deform.recovery import LocalPlanner

        super().__init__(spec)
        self.config = RecoveryConfig() if config is None else config
        self.planner = LocalPlanner(self.config)
        self.detours = 0

    def reset(self) -> None:
        self.detours = 0

    def seen_points(self, pos: np.ndarray, heading: np.ndarray, lidar: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """The team's hit points ``(K, 2)`` of one step (m): every robot's lidar hits, less those
        within ``radius + 5 cm`` of a robot's centre, and its depth-camera hits."""
        from .common import ray_points

        spec = self.spec
        parts = []
        if spec.layout.lidar_rays:
            pts = ray_points(pos, heading, lidar, spec.lidar_offsets, spec.lidar.range_max)
            if len(pts):
                d2 = ((pts[:, None, :] - pos[None]) ** 2).sum(-1).min(axis=1)
                pts = pts[d2 > (spec.radius + 0.05) ** 2]
            parts.append(pts)
        if spec.layout.depth_rays:
            parts.append(ray_points(pos, heading, depth, spec.depth_offsets, spec.depth.range_max))
        return np.vstack(parts) if parts else np.zeros((0, 2))

    def ways(self, observations: np.ndarray, index: np.ndarray | list[int]) -> tuple[np.ndarray, list[str]]:
        """Each live robot's way point ``(k, 2)`` (world frame, m) and how it was found
        (``"straight"``, ``"detour"``, ``"moved"`` or ``"none"``, as
        :meth:`~deform_policies.deform.recovery.LocalPlanner.waypoint`)."""
        spec, rc = self.spec, self.config
        f = spec.layout.decode(np.atleast_2d(np.asarray(observations, np.float64)))
        pos, heading = f["pose"][:, :2], f["pose"][:, 2]
        pts = self.seen_points(pos, heading, f["lidar"], f["depth"])
        ways = np.empty((len(pos), 2))
        hows = []
        for i in range(len(pos)):
            goal = f["lookahead"][i]
            lo, hi = np.minimum(pos[i], goal) - rc.window, np.maximum(pos[i], goal) + rc.window
            near = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
            ways[i], how = self.planner.waypoint(pos[i], goal, near)
            hows.append(how)
            self.detours += int(how != "straight")
        return ways, hows

    def __call__(self, observations: np.ndarray, index: np.ndarray | list[int]) -> np.ndarray:
        spec = self.spec
        obs = np.atleast_2d(np.asarray(observations, np.float64))
        out = ego_features(spec, obs, index)
        ways, hows = self.ways(obs, index)
        straight = np.array([h == "straight" for h in hows])
        if straight.all():
            return out  # every line clear: exactly ego-v1 (the env's own body-frame look-ahead points)
        f = spec.layout.decode(obs)
        x, y, th = f["pose"][:, 0], f["pose"][:, 1], f["pose"][:, 2]
        c, s = np.cos(th), np.sin(th)
        dx, dy = ways[:, 0] - x, ways[:, 1] - y
        rel = np.stack([c * dx + s * dy, -s * dx + c * dy], axis=1) / max(spec.lookahead, 1e-6)
        norm = np.linalg.norm(rel, axis=1, keepdims=True)
        rel = rel * np.minimum(1.0, _WAY_CLIP / np.maximum(norm, 1e-9))
        at = 2 + 5 * (spec.num_robots - 1)  # the look-ahead block
        out[~straight, at : at + 2] = rel[~straight].astype(np.float32)
        return out


def feature_map(name: str, spec: TeamSpec) -> FeatureMap:
    """A fresh per-episode map ``name`` (one of :data:`FEATURE_MAPS`) for ``spec``.

    Raises:
        ValueError: an unknown name (the message lists the known ones).
    """
    if name == "ego-v1":
        return FeatureMap(spec)
    if name == "ego-v2":
        return WayFeatures(spec)
    raise ValueError(f"unknown feature map {name!r}; known: {', '.join(FEATURE_MAPS)}")


def episode_features(name: str, spec: TeamSpec, observations: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Features ``(T*N, F)`` of a recorded episode: rows of observations ``(T*N, obs_size)`` step
    by step in agent order with their robot indices (a step starts where the index does not
    rise), as :class:`deform_env.rollout.RecordTeam` keeps them; the map is run step by step."""
    index = np.asarray(index, int)
    if name == "ego-v1":
        return ego_features(spec, observations, index)
    fmap = feature_map(name, spec)
    starts = np.flatnonzero(np.r_[True, index[1:] <= index[:-1]])
    ends = np.r_[starts[1:], len(index)]
    parts = [fmap(observations[a:b], index[a:b]) for a, b in zip(starts, ends)]
    return np.concatenate(parts) if parts else np.zeros((0, feature_size(spec)), np.float32)
