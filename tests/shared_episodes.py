"""Whole episodes that several tests read, run once per test session.

Some tests look at the same episode: the recorded action fingerprints read the first 200 steps
of a policy's corridor episode (seed 0, 4 robots), the baselines' smoke test its first 100 and
the arrival tests all of it.  :func:`shared_episode` runs such an episode once, for every test
and every pytest-xdist worker of the session, and keeps what the tests read: the actions, the
trajectory, the metrics, the formation history and the policy's diagnostics.  An episode is the
same whichever test asks first (the same seed gives the same episode, bit for bit; that is
tested on its own, by ``test_determinism*.py`` and the fingerprints).

The episodes are kept in a directory that ``conftest.py`` makes afresh for each session and
removes at its end (in the system's temporary directory, named by the environment variable
``DEFORM_TEST_SHARED``, which pytest-xdist workers inherit), under a file lock, so that the first worker to ask runs the
episode and the other waits for it.  Without the variable (this module imported by a script,
or pytest run with ``--noconftest``) each call runs its episode.
"""

from __future__ import annotations

import fcntl
import os
import pickle
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: the environment variable naming the session's directory of shared episodes
ENV_VAR = "DEFORM_TEST_SHARED"

#: policies whose whole corridor episode (seed 0, 4 robots) several tests read: the
#: fingerprints, the arrival tests of the expert, its released profile and the baselines, and
#: the baselines' smoke test
CORRIDOR_WHOLE = ("deform", "deform-released", "park", "quan", "convex-region", "orca")
#: policies whose first 200 corridor steps the fingerprints and the baselines' smoke test read
CORRIDOR_FIRST_200 = ("deform-no-reconfig", "deform-no-assign", "deform-no-refine")


@dataclass
class SharedEpisode:
    """What the tests read of one whole episode.

    Attributes:
        actions: each step's actions, float32 ``(N, 2)`` in agent order (as
            :class:`deform_env.rollout.RecordActions` keeps them).
        trajectory: ``(steps + 1, N, 3)`` x, y (m) and heading (rad) at steps 0..steps.
        metrics: the env's episode metrics (``{}`` when ``limit`` ended the episode).
        formations: the formation history (:attr:`deform_env.rollout.Episode.formations`).
        diagnostics: the policy's ``diagnostics`` after the episode, if it has any.
        steps: env steps taken.
        path: the world's guidance path (:class:`deform_env.guidance.GuidancePath`).
    """

    actions: list[np.ndarray]
    trajectory: np.ndarray
    metrics: dict[str, Any]
    formations: list[str]
    diagnostics: dict[str, Any] = field(default_factory=dict)
    steps: int = 0
    path: Any = None


def _run(policy: str, scenario: str, seed: int, num_robots: int, limit: int | None) -> SharedEpisode:
    import deform_env
    from deform_env.registry import make_policy
    from deform_env.rollout import RecordActions, rollout

    rec = RecordActions(limit=limit)
    env = deform_env.parallel_env(scenario=scenario, num_robots=num_robots)
    pol = make_policy(policy)
    ep = rollout(env, pol, seed, hooks=[rec])
    diag = getattr(pol, "diagnostics", None)
    return SharedEpisode(rec.actions, np.array(env.snapshot().trajectory), dict(ep.metrics), list(ep.formations),
                         dict(diag) if isinstance(diag, dict) else {}, int(ep.steps), env.path)


def shared(name: str, make: Callable[[], Any]) -> Any:
    """``make()``, made at most once per test session under ``name`` and shared by every
    test and worker (module docstring); it must pickle."""
    root = os.environ.get(ENV_VAR)
    if not root:
        return make()
    name = name.replace("/", "_").replace(":", "_")
    path = Path(root) / f"{name}.pkl"
    with open(Path(root) / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # another worker making it: wait for it
        try:
            if path.exists():
                with open(path, "rb") as f:
                    return pickle.load(f)
            value = make()
            tmp = path.with_suffix(".tmp")
            with open(tmp, "wb") as f:
                pickle.dump(value, f)
            tmp.replace(path)
            return value
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def shared_episode(policy: str, scenario: str = "corridor", seed: int = 0, num_robots: int = 4, limit: int | None = None) -> SharedEpisode:
    """The episode of the registered ``policy`` on ``scenario`` (to its own time limit, or to
    ``limit`` steps), run at most once per test session (module docstring)."""
    return shared(f"episode|{policy}|{scenario}|{seed}|{num_robots}|{limit}", lambda: _run(policy, scenario, seed, num_robots, limit))


def corridor_episode(policy: str, steps: int | None = None) -> SharedEpisode | None:
    """The shared corridor episode (seed 0, 4 robots) of ``policy`` that holds its first
    ``steps`` steps (None: the whole episode): whole for :data:`CORRIDOR_WHOLE`, to 200 steps for
    :data:`CORRIDOR_FIRST_200`; None for another policy or more steps (the caller runs its own)."""
    if policy in CORRIDOR_WHOLE:
        return shared_episode(policy)
    if policy in CORRIDOR_FIRST_200 and steps is not None and steps <= 200:
        return shared_episode(policy, limit=200)
    return None
