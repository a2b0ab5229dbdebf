"""The ``Policy`` contract every controller of this project follows.

A policy drives the whole team from the observations only (plus, for team policies, the state
its own robots broadcast to each other, which it holds itself); it never touches the env's
world.  The env tells it what it may know in advance at reset, as a
:class:`~deform_env.spec.TeamSpec`.

==============================  ==============================================================
method                          contract
==============================  ==============================================================
``reset(spec, seed=None)``      called after ``env.reset(seed=...)`` with ``env.team_spec``
                                and the same seed; a seeded policy is deterministic
``act(observations)``           ``{agent: obs (float32)}`` of the live agents ->
                                ``{agent: action}``, each ``Box(-1, 1, (2,))``
``intended_formation()``        optional: the current :class:`FormationTarget`, or None
                                (the default: the policy commands no formation)
``formation_history()``         optional: names of the formations used, in order, or None
                                (the default: not reported)
==============================  ==============================================================

:func:`deform_env.rollout.rollout` runs an episode of any object with ``reset`` and ``act``;
subclassing :class:`Policy` gives the optional methods their defaults.
"""

from __future__ import annotations

import numpy as np

from .spec import TeamSpec

__all__ = ["Policy", "FormationTarget"]


class FormationTarget(dict):
    """What a formation-commanding policy reports: ``{"name": str, "positions": (N, 2) array in
    robot order (m), "heading": rad, "assignment": {agent: slot}, "leader": agent}`` (keys may be
    missing where they do not apply)."""


class Policy:
    """A team controller (see the module docstring for the contract)."""

    def reset(self, spec: TeamSpec, seed: int | None = None) -> None:
        """Start an episode of the team described by ``spec``; ``seed`` seeds any randomness."""
        raise NotImplementedError

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Actions ``{agent: (2,) array in [-1, 1]}`` for the live agents' observations."""
        raise NotImplementedError

    def intended_formation(self) -> FormationTarget | dict | None:
        """The formation the policy steers to now, or None (it commands none)."""
        return None

    def formation_history(self) -> list[str] | None:
        """Names of the formations used this episode, in order, or None (not reported)."""
        return None
