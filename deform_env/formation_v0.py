"""Versioned entry points (the PettingZoo convention): ``env``, ``parallel_env``, ``raw_env``.

``parallel_env(**kwargs)`` is :class:`~deform_env.env.FormationParallelEnv`; ``raw_env`` is its
AEC conversion and ``env`` the AEC conversion with PettingZoo's order-enforcing wrapper.  Every
function takes the env's keyword arguments, including ``scenario`` and ``max_cycles``.
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils import parallel_to_aec, wrappers

from .env import FormationParallelEnv

__all__ = ["env", "parallel_env", "raw_env"]


def parallel_env(scenario: Any = "corridor", max_cycles: int | None = None, **kwargs: Any) -> FormationParallelEnv:
    """The parallel env (see :class:`FormationParallelEnv` for the arguments)."""
    return FormationParallelEnv(scenario=scenario, max_cycles=max_cycles, **kwargs)


def raw_env(scenario: Any = "corridor", max_cycles: int | None = None, **kwargs: Any):
    """The AEC view of :func:`parallel_env`."""
    return parallel_to_aec(parallel_env(scenario=scenario, max_cycles=max_cycles, **kwargs))


def env(scenario: Any = "corridor", max_cycles: int | None = None, **kwargs: Any):
    """The AEC view with PettingZoo's order-enforcing wrapper."""
    return wrappers.OrderEnforcingWrapper(raw_env(scenario=scenario, max_cycles=max_cycles, **kwargs))
