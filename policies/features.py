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

The same function serves training (the VecEnv adapter), imitation and the ``sb3:`` policy
loader, so a saved model always sees the features it was trained on: a model's ``.json``
sidecar names its feature map (``"features": FEATURES``) and the loader refuses a model made
for another one.
"""

from __future__ import annotations

import numpy as np

from deform_env.spec import TeamSpec

__all__ = ["FEATURES", "feature_size", "ego_features"]

#: name of this feature map; bump it whenever ``ego_features`` changes
FEATURES = "ego-v1"


def feature_size(spec: TeamSpec) -> int:
    """Length of one robot's feature vector."""
    n = spec.num_robots
    return 2 + 5 * (n - 1) + 2 + 3 + spec.layout.lidar_rays + spec.layout.depth_rays + n


def ego_features(spec: TeamSpec, observations: np.ndarray, index: np.ndarray | None = None) -> np.ndarray:
    """Features ``(B, F)`` of observation vectors ``(B, obs_size)``.

    Args:
        spec: the team spec (layout, limits, sensor ranges).
        observations: rows of robots' observations.
        index: ``(B,)`` robot index of each row (default: row i is robot i).
    """
    obs = np.atleast_2d(np.asarray(observations, np.float64))
    b, n = len(obs), spec.num_robots
    f = spec.layout.decode(obs)
    idx = np.arange(b) % n if index is None else np.asarray(index, int)
    x, y, th = f["pose"][:, 0], f["pose"][:, 1], f["pose"][:, 2]
    c, s = np.cos(th), np.sin(th)
    mates = f["teammates"].reshape(b, n - 1, 5)
    dx, dy = mates[..., 0] - x[:, None], mates[..., 1] - y[:, None]
    rel = np.stack([(c[:, None] * dx + s[:, None] * dy) / 3.0, (-s[:, None] * dx + c[:, None] * dy) / 3.0,
                    np.cos(mates[..., 2] - th[:, None]), np.sin(mates[..., 2] - th[:, None]), mates[..., 3] / spec.v_max], axis=-1)
    look = f["lookahead_rel"] / max(spec.lookahead, 1e-6)
    g = f["goal_rel"]
    gd = np.linalg.norm(g, axis=1, keepdims=True)
    goal = np.hstack([g / np.maximum(gd, 1e-6), np.minimum(gd, 5.0) / 5.0])
    vel = f["velocity"] / np.array([spec.v_max, spec.w_max])
    parts = [vel, rel.reshape(b, -1), look, goal]
    if spec.layout.lidar_rays:
        parts.append(f["lidar"] / spec.lidar.range_max)
    if spec.layout.depth_rays:
        parts.append(f["depth"] / spec.depth.range_max)
    parts.append(np.eye(n)[idx])
    return np.hstack(parts).astype(np.float32)
