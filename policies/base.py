"""The ``Policy`` protocol every controller of this project follows.

A policy acts on the observations only (plus, for team policies, the state its own robots
broadcast to each other, which it holds itself); it never touches the env's world.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from deform_env.spec import TeamSpec

__all__ = ["Policy", "FormationTarget"]


class FormationTarget(dict):
    """What a formation-commanding policy reports: ``{"name": str, "positions": (N, 2) array,
    "assignment": {agent: slot}, "leader": agent}`` (keys may be missing if not applicable)."""


@runtime_checkable
class Policy(Protocol):
    """A team controller.

    ``reset`` is called after ``env.reset`` with the env's :class:`TeamSpec`; ``act`` maps the
    live agents' observations to their actions (``Box(-1, 1, (2,))`` each).  Policies that
    command formations also implement ``intended_formation()`` (a :class:`FormationTarget` or
    None) and ``formation_history()`` (the names of the formations used, in order).
    """

    def reset(self, spec: TeamSpec, seed: int | None = None) -> None: ...

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]: ...
