"""The one mapping between a robot's normalised action and its unicycle command.

==========  ===================================  ==================================
index       action ``a`` in ``[-1, 1]``          command
==========  ===================================  ==================================
0           speed                                ``v = (a + 1) / 2 * v_max`` in [0, v_max], m/s
1           turn                                 ``w = a * w_max`` in [-w_max, w_max], rad/s
==========  ===================================  ==================================

The env drives its robots with :func:`action_to_command`; controllers that think in
(v, w) convert with :func:`command_to_action` (also ``TeamSpec.action_from_command``).
"""

from __future__ import annotations

import functools
import operator
from typing import Any

import numba as nb
import numpy as np

__all__ = ["parse_actions", "action_to_command", "command_to_action", "commands"]


def action_to_command(action: np.ndarray, v_max: float, w_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Unicycle commands ``(v, w)`` (m/s, rad/s) for normalised actions ``(..., 2)``, clipped to [-1, 1] first."""
    a = np.clip(np.asarray(action, float), -1.0, 1.0)
    return 0.5 * (a[..., 0] + 1.0) * v_max, a[..., 1] * w_max


def command_to_action(v: np.ndarray | float, w: np.ndarray | float, v_max: float, w_max: float) -> np.ndarray:
    """Normalised float32 action(s) ``(..., 2)`` for unicycle commands, clipped to the limits first."""
    v = np.clip(np.asarray(v, float), 0.0, v_max)
    w = np.clip(np.asarray(w, float), -w_max, w_max)
    return np.stack([2.0 * v / v_max - 1.0, w / w_max], axis=-1).astype(np.float32)


def check_action(agent: str, action: Any) -> np.ndarray:
    """One agent's action as ``(2,)`` float64; ValueError naming the agent for a non-numeric
    value, a wrong shape, NaN or inf (the checks of :func:`parse_actions`)."""
    try:
        v = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"action for {agent!r} is not numeric: {action!r}") from None
    if v.shape != (2,):
        raise ValueError(f"action for {agent!r} must have shape (2,), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"action for {agent!r} contains NaN or inf: {v.tolist()}")
    return v


def parse_actions(actions: Any, agents: list[str], possible_agents: list[str]) -> np.ndarray:
    """The live ``agents``' actions as ``(N, 2)`` float64 in ``possible_agents`` order (rows of
    finished agents are zero); ValueError naming the agent for a missing or unknown agent, a
    non-numeric value, a wrong shape, NaN or inf.  Values are not clipped here."""
    if not isinstance(actions, dict):
        raise ValueError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
    if len(actions) == len(agents) == len(possible_agents):  # fast path: a full, well-formed dict
        try:
            out = np.array([actions[a] for a in possible_agents], dtype=np.float64)
            if out.shape == (len(possible_agents), 2) and np.isfinite(out).all():
                return out
        except (KeyError, TypeError, ValueError):
            pass
    for a in actions:
        if a not in possible_agents:
            raise ValueError(f"unknown agent {a!r} in actions; agents are {possible_agents}")
    out = np.zeros((len(possible_agents), 2))
    for i, a in enumerate(possible_agents):
        if a not in agents:
            continue
        if a not in actions:
            raise ValueError(f"missing action for agent {a!r}")
        out[i] = check_action(a, actions[a])
    return out


@nb.njit(cache=True)
def _commands(act, v_max, w_max):  # pragma: no cover - compiled
    """``(finite, v (N,), w (N,), clipped components (N,))`` of actions ``(N, 2)``, as
    :func:`action_to_command` computes them."""
    n = act.shape[0]
    v = np.empty(n)
    w = np.empty(n)
    clipped = np.zeros(n, np.int64)
    for i in range(n):
        a0, a1 = act[i, 0], act[i, 1]
        if not (np.isfinite(a0) and np.isfinite(a1)):
            return False, v, w, clipped
        clipped[i] = (a0 < -1.0 or a0 > 1.0) + (a1 < -1.0 or a1 > 1.0)
        a0, a1 = min(max(a0, -1.0), 1.0), min(max(a1, -1.0), 1.0)
        v[i] = 0.5 * (a0 + 1.0) * v_max
        w[i] = a1 * w_max
    return True, v, w, clipped


@functools.lru_cache(maxsize=64)
def _getter(agents: tuple[str, ...]) -> operator.itemgetter:
    """``itemgetter`` of the agents' actions, in order (one per team of two or more)."""
    return operator.itemgetter(*agents)


def commands(actions: Any, agents: list[str], possible_agents: list[str], v_max: float, w_max: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The env's step input: ``(v (N,) m/s, w (N,) rad/s, clipped (N,))`` for an action dict,
    the values :func:`parse_actions`, :func:`action_to_command` and the count of out-of-range
    components give (and the same ``ValueError`` for bad input); a full, well-formed dict takes
    a compiled fast path."""
    if isinstance(actions, dict) and len(actions) == len(agents) == len(possible_agents) and possible_agents:
        try:
            # float32 arrays (the action space's) are stacked as they are and widened once, the
            # same values as a float64 conversion of each; any other kind takes that conversion
            vals = _getter(tuple(possible_agents))(actions) if len(possible_agents) > 1 else [actions[possible_agents[0]]]
            out = np.array(vals)
            out = out.astype(np.float64) if out.dtype == np.float32 else np.array(vals, dtype=np.float64)
        except (KeyError, TypeError, ValueError):
            out = None
        if out is not None and out.shape == (len(possible_agents), 2):
            finite, v, w, clipped = _commands(out, float(v_max), float(w_max))
            if finite:
                return v, w, clipped
    act = parse_actions(actions, agents, possible_agents)
    v, w = action_to_command(act, v_max, w_max)
    return v, w, ((act < -1.0) | (act > 1.0)).sum(axis=1)
