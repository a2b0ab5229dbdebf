"""The ``infos`` of a :class:`~deform_env.env.FormationParallelEnv` step, built when first read.

At N = 50 robots the ``infos`` dict of a step (one dict of 12 entries per robot, two of them
dicts again) took about 80 us to build, about a tenth of the whole step, and a training loop
that never reads them paid it every step.  :class:`LazyInfos` (``lazy_infos=True``) keeps the
step's arrays (the values every entry is made from) and builds every robot's dict the first
time a value is read: ``infos[agent]``, ``get``, ``values``/``items``, ``==``, ``repr``,
``copy``, ``dict(infos)``, ``{**infos}``, JSON, pickling, copies and writes.  After that it
holds exactly the dicts the eager build gives, and it behaves as one.

It subclasses ``dict``, so ``isinstance(infos, dict)`` holds, and its keys (the live agents)
are there from the start, so ``len``, ``in`` and iterating over the keys build nothing.  Code
that reads a value through CPython's C API alone, skipping the mapping's methods
(``PyDict_GetItem`` on an unread mapping), would see None; call :meth:`LazyInfos.materialize`
first there.

================  ===========================================================================
entry             value (per robot)
================  ===========================================================================
``collisions``    ``{"obstacle": int, "robot": int}``: collision events of this step
``collision_count``  events so far in the episode
``in_contact``    touching something after the step (bool)
``clearance``     distance to the nearest obstacle, m
``robot_clearance``  distance to the nearest other robot, m (surface to surface)
``formation``     the closest library shape (team-wide)
``formation_error``  its error, m (team-wide)
``arrived``       within ``goal_radius`` of the goal (bool)
``action_clipped``  action components clipped this step; ``action_clipped_total`` so far
``obs_clipped``   observation components clipped this step
``reward_terms``  the five reward terms (``progress``, ``formation``, ``collision``,
                  ``goal``, ``time``)
``episode``       on the last step only: the episode metrics and SB3's ``r``, ``l``, ``t``
================  ===========================================================================
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from .rewards import TERMS as REWARD_TERMS

__all__ = ["LazyInfos", "build_infos"]


def build_infos(
    agents: Sequence[str], contact: np.ndarray, clearance: np.ndarray, robot_clearance: np.ndarray, goal_dist: np.ndarray, goal_radius: float,
    collision_count: np.ndarray, formation: str, formation_error: float, events_obstacle: np.ndarray, events_robot: np.ndarray,
    action_clipped: np.ndarray, action_clipped_total: np.ndarray, obs_clipped: np.ndarray, terms: np.ndarray | None, shared_terms: bool,
    episode: dict | None, returns: np.ndarray | None, steps: int,
) -> dict[str, dict]:
    """Every agent's info dict of a step (the table of the module docstring).

    Args:
        agents: the live agents, in order.
        contact, clearance, robot_clearance, goal_dist: ``(N,)`` per robot (bool, m, m, m).
        goal_radius: the arrival radius, m (``arrived``: ``goal_dist <= goal_radius``).
        collision_count: ``(N,)`` collision events so far.
        formation, formation_error: the closest shape's name and its error (m).
        events_obstacle, events_robot: ``(N,)`` this step's collision events.
        action_clipped, action_clipped_total, obs_clipped: ``(N,)`` clipped components.
        terms: ``(5, N)`` reward terms, or None (all zero: a reset).
        shared_terms: the terms are team-wide (every column the same floats).
        episode: the episode summary on the last step, else None.
        returns: ``(N,)`` each robot's return (read only with ``episode``).
        steps: control steps so far.
    """
    t0, t1, t2, t3, t4 = REWARD_TERMS
    n = len(agents)
    if terms is not None and shared_terms:
        # team-shared rewards: every robot's terms are the same floats (kernels.rewards writes
        # one value per term), so one dict and a copy of it per robot
        first = dict(zip(REWARD_TERMS, terms[:, 0].tolist()))
        terms_of = [first] + [first.copy() for _ in range(n - 1)]
    elif terms is not None:  # a literal per robot (dict(zip(...)) costs twice as much at N = 50)
        terms_of = [{t0: a, t1: b, t2: c, t3: d, t4: e} for a, b, c, d, e in terms.T.tolist()]
    else:
        terms_of = [dict.fromkeys(REWARD_TERMS, 0.0) for _ in range(n)]
    infos = {}
    for a, eo, er, cnt, con, cl, clr, arr, ac, at, oc, rt in zip(
        agents, events_obstacle.tolist(), events_robot.tolist(), collision_count.tolist(), contact.tolist(),
        clearance.tolist(), robot_clearance.tolist(), (goal_dist <= goal_radius).tolist(), action_clipped.tolist(),
        action_clipped_total.tolist(), obs_clipped.tolist(), terms_of,
    ):
        infos[a] = {
            "collisions": {"obstacle": eo, "robot": er},
            "collision_count": cnt,
            "in_contact": con,
            "clearance": cl,
            "robot_clearance": clr,
            "formation": formation,
            "formation_error": formation_error,
            "arrived": arr,
            "action_clipped": ac,
            "action_clipped_total": at,
            "obs_clipped": oc,
            "reward_terms": rt,
        }
    if episode is not None:
        for i, a in enumerate(agents):
            # r, l, t: the episode record of Gymnasium/SB3 monitors (this robot's return, steps, s)
            infos[a]["episode"] = {**episode, "r": float(returns[i]), "l": int(steps), "t": episode["time"]}
    return infos


def _reads(name: str):
    """``dict.<name>`` after the build (a read or a write of the mapping)."""
    method = getattr(dict, name)

    def read(self, *args, **kwargs):
        if self._record is not None:
            self.materialize()
        return method(self, *args, **kwargs)

    read.__name__ = name
    read.__doc__ = method.__doc__
    return read


class LazyInfos(dict):
    """``{agent: info dict}`` of one step, built by :func:`build_infos` when first read.

    Args:
        record: the step's arguments of :func:`build_infos`, positional: its own arrays, none
            that the env writes again later (None: an empty mapping).
    """

    __slots__ = ("_record",)

    def __init__(self, record: tuple | None = None) -> None:
        super().__init__(dict.fromkeys(record[0]) if record is not None else ())
        self._record: tuple | None = record

    def materialize(self) -> LazyInfos:
        """Build every agent's dict now (once; later calls do nothing) and return ``self``."""
        r = self._record
        if r is not None:
            self._record = None
            dict.update(self, build_infos(*r))
        return self

    @property
    def built(self) -> bool:
        """Whether the agents' dicts exist yet."""
        return self._record is None

    def __iter__(self) -> Iterator[str]:
        # the keys need no build; a Python-level __iter__ also keeps dict(infos) and
        # {**infos} off CPython's fast path that copies a dict's values without __getitem__
        return dict.__iter__(self)

    def __reduce_ex__(self, protocol: Any):  # pickles, copies and deep copies as a plain dict
        return dict, (dict(self.items()),)

    __getitem__ = _reads("__getitem__")
    __repr__ = _reads("__repr__")
    __or__ = _reads("__or__")
    __ror__ = _reads("__ror__")
    __ior__ = _reads("__ior__")
    __reversed__ = _reads("__reversed__")
    __setitem__ = _reads("__setitem__")
    __delitem__ = _reads("__delitem__")
    __sizeof__ = _reads("__sizeof__")
    values = _reads("values")
    items = _reads("items")
    get = _reads("get")
    pop = _reads("pop")
    popitem = _reads("popitem")
    setdefault = _reads("setdefault")
    update = _reads("update")
    clear = _reads("clear")

    def __eq__(self, other: object) -> bool:
        self.materialize()
        if isinstance(other, LazyInfos):
            other.materialize()
        return dict.__eq__(self, other)

    def __ne__(self, other: object) -> bool:
        eq = self.__eq__(other)
        return eq if eq is NotImplemented else not eq

    def copy(self) -> dict:
        """A plain ``dict`` of the same (built) agents' dicts."""
        return dict(self.items())
