"""A simple path-following team controller (registry key ``path-follower``).

Every robot steers to its own look-ahead point on the guidance path (pure pursuit on the
unicycle), so the team merges into a column along the path.  Spacing comes from the teammate
broadcast in the observation: a robot slows down, and stops, when a teammate is close in front
of it (inside a +-60 degree cone, closer than ``spacing``); when two robots see each other in
front, the one with the higher index yields, so they never wait for each other; a robot also
yields to a lower-index teammate close beside it (within 100 degrees of its heading), which
orders the merge at the start.  Near the goal
(within the arrival radius plus ``approach``) each robot heads instead for its own arrival
point on a circle of ``arrival_fraction`` x the arrival radius around the goal, and stops there.
No formation is commanded: this is the reference for "navigation without formation control".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deform_env.geometry import wrap_angle
from deform_env.policy import Policy
from deform_env.spec import TeamSpec

__all__ = ["PathFollowerConfig", "PathFollower"]


@dataclass(frozen=True)
class PathFollowerConfig:
    """Gains and distances.

    Attributes:
        k_turn: turn-rate gain, (rad/s) per rad of heading error.
        spacing: keep at least this centre distance to a teammate in front, m.
        cone_deg: half-angle of the "in front" cone, degrees.
        approach: switch to the arrival points this far outside the goal radius, m.
        arrival_fraction: radius of the circle of arrival points, as a fraction of the goal radius.
        arrival_tolerance: stop within this distance of the arrival point, m.
    """

    k_turn: float = 2.0
    spacing: float = 0.55
    cone_deg: float = 60.0
    approach: float = 1.0
    arrival_fraction: float = 0.5
    arrival_tolerance: float = 0.1


class PathFollower(Policy):
    """Pure pursuit of the look-ahead point with broadcast-based spacing (see module docstring)."""

    def __init__(self, config: PathFollowerConfig = PathFollowerConfig()) -> None:
        self.config = config
        self.spec: TeamSpec | None = None

    def reset(self, spec: TeamSpec, seed: int | None = None) -> None:
        self.spec = spec

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        spec, c = self.spec, self.config
        if spec is None:
            raise RuntimeError("PathFollower.act() before reset(spec)")
        out = {}
        cone = np.radians(c.cone_deg)
        for agent, o in observations.items():
            f = spec.layout.decode(o)
            x, y, th = (float(v) for v in f["pose"])
            i = spec.agents.index(agent)
            tx, ty = f["lookahead_rel"]
            gx, gy = (float(g) for g in f["goal"])
            arriving = np.hypot(gx - x, gy - y) < spec.goal_radius + c.approach
            if arriving:
                ang = 2 * np.pi * i / spec.num_robots
                rad = c.arrival_fraction * spec.goal_radius
                ax, ay = gx + rad * np.cos(ang) - x, gy + rad * np.sin(ang) - y
                tx, ty = np.cos(th) * ax + np.sin(th) * ay, -np.sin(th) * ax + np.cos(th) * ay
            err = float(np.arctan2(ty, tx))
            w = c.k_turn * err
            v = spec.v_max * max(0.0, np.cos(err)) ** 2
            mates = f["teammates"]
            names = spec.teammates_of(agent)
            for (mx, my, mth, _, _), name in zip(mates, names):
                dx, dy = mx - x, my - y
                d = float(np.hypot(dx, dy))
                bearing = wrap_angle(float(np.arctan2(dy, dx)) - th)
                j = spec.agents.index(name)
                if i > j and d < c.spacing + 0.25 and abs(bearing) < np.radians(100.0):
                    v *= float(np.clip((d - c.spacing) / 0.25, 0.0, 1.0))  # merging side by side
                    continue
                if d < c.spacing + 0.3 and abs(bearing) < cone:
                    back = wrap_angle(float(np.arctan2(-dy, -dx)) - float(mth))
                    mutual = abs(back) < cone
                    if mutual and i < j:
                        continue  # the lower index goes first
                    v *= float(np.clip((d - c.spacing) / 0.3, 0.0, 1.0))
            if arriving and np.hypot(tx, ty) < c.arrival_tolerance:
                v, w = 0.0, 0.0
            out[agent] = spec.action_from_command(v, np.clip(w, -spec.w_max, spec.w_max))
        return out
