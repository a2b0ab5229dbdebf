"""The virtual structure the formation-keeping baselines carry along the guidance path.

The nominal shape (the team's starting formation, or a commanded one) is centred on the team's
mean look-ahead point — the goal on the last stretch — and turned to the path direction (the
direction from the team's centroid to that point, updated while it is longer than 0.2 m).  With
``hold=True`` (Table II) it stays where the team started, facing the team's mean heading.
Robot i keeps slot i.
"""

from __future__ import annotations

import numpy as np

from deform_env.formations import rotate
from deform_env.spec import TeamSpec
from policies.deform.perception import TeamView

__all__ = ["VirtualStructure"]


class VirtualStructure:
    """Slot positions of a fixed shape moving with the team (see the module docstring).

    Args:
        spec: the team spec (library, look-ahead distance).
        shape: library formation name.
        hold: keep the shape at the starting centroid instead of moving along the path.
    """

    def __init__(self, spec: TeamSpec, shape: str, hold: bool = False) -> None:
        self.spec = spec
        self.shape = spec.library[shape].name
        slots = spec.library[self.shape].slots
        self.nominal = slots - slots.mean(axis=0)  # (N, 2), centred
        self.hold = hold
        self.heading: float | None = None
        self._anchor: np.ndarray | None = None

    def slots(self, view: TeamView) -> np.ndarray:
        """This step's slot positions ``(N, 2)``, m (robot i's is row i)."""
        centre, ahead = view.pos.mean(axis=0), view.lookahead.mean(axis=0)
        if self.hold:
            if self._anchor is None:
                self._anchor = centre.copy()
                self.heading = float(np.arctan2(np.sin(view.heading).mean(), np.cos(view.heading).mean()))
            return self._anchor + rotate(self.nominal, self.heading)
        near_goal = np.linalg.norm(view.goal - ahead) < 1e-3 and np.linalg.norm(view.goal - centre) < self.spec.lookahead
        d = ahead - centre
        if self.heading is None or (not near_goal and np.hypot(*d) > 0.2):
            self.heading = float(np.arctan2(d[1], d[0]))
        return (view.goal if near_goal else ahead) + rotate(self.nominal, self.heading)

    def target(self, slots: np.ndarray) -> dict:
        """The ``intended_formation()`` record for these slots."""
        return {"name": self.shape, "heading": self.heading, "positions": np.asarray(slots).copy()}
