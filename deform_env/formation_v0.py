"""Versioned entry points (the PettingZoo convention): ``env``, ``parallel_env``, ``raw_env``.

``parallel_env(**kwargs)`` is :class:`~deform_env.env.FormationParallelEnv`; ``raw_env`` is its
AEC conversion and ``env`` the AEC conversion with PettingZoo's order-enforcing wrapper.  Every
function takes the env's keyword arguments, including ``scenario`` and ``max_cycles``.
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils import wrappers
from pettingzoo.utils.conversions import parallel_to_aec_wrapper

from .actions import check_action
from .env import FormationParallelEnv

__all__ = ["env", "parallel_env", "raw_env"]


def parallel_env(scenario: Any = "corridor", max_cycles: int | None = None, **kwargs: Any) -> FormationParallelEnv:
    """The parallel env (see :class:`FormationParallelEnv` for the arguments)."""
    return FormationParallelEnv(scenario=scenario, max_cycles=max_cycles, **kwargs)


class _CheckedAEC(parallel_to_aec_wrapper):
    """PettingZoo's AEC view of a parallel env, each action checked when it is given.

    The conversion keeps the actions until the last agent has acted and only then steps the
    parallel env, so a bad action would raise at another agent's step and stay stored (every
    later step raising again until ``reset``).  Here it raises at once, naming its agent
    (:func:`~deform_env.actions.check_action`), and nothing is stored: the same agent acts again.
    """

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        if not (self.terminations.get(agent) or self.truncations.get(agent)):
            check_action(agent, action)
        super().step(action)


def raw_env(scenario: Any = "corridor", max_cycles: int | None = None, **kwargs: Any):
    """The AEC view of :func:`parallel_env` (PettingZoo's conversion with its order-enforcing
    wrapper, each action checked when it is given)."""
    return wrappers.OrderEnforcingWrapper(_CheckedAEC(parallel_env(scenario=scenario, max_cycles=max_cycles, **kwargs)))


def env(scenario: Any = "corridor", max_cycles: int | None = None, **kwargs: Any):
    """The AEC view with PettingZoo's order-enforcing wrapper."""
    return wrappers.OrderEnforcingWrapper(raw_env(scenario=scenario, max_cycles=max_cycles, **kwargs))
