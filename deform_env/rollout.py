"""One episode of a policy in the env: the one loop every part of the project runs.

``rollout(env, policy, seed)`` resets both (``env.reset(seed)``, then
``policy.reset(env.team_spec, seed)``) and steps until the episode ends: each step it asks the
policy for actions, hands the policy's intended formation to the env (for the ``*_own``
metrics and the frame), steps the env and calls the hooks.  It returns an :class:`Episode`.

Hooks watch, record or render without their own loop: any object with some of

===============================  ==============================================================
method                           called
===============================  ==============================================================
``on_reset(env, obs, infos)``    after both resets
``on_step(env, step)``           after every env step with a :class:`Step`; returning True
                                 ends the rollout early (the Table II convergence runs)
``on_end(env, episode)``         once, with the finished :class:`Episode`
===============================  ==============================================================

:class:`RenderFrames`, :class:`RecordTeam` and :class:`RecordActions` are the hooks most
callers need.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Step", "Episode", "rollout", "RenderFrames", "RecordTeam", "RecordActions", "ProgressBar"]


@dataclass
class Step:
    """One env step as a hook sees it.

    Attributes:
        index: 1-based step number (``env.steps`` after the step).
        observations: what the policy acted on; actions: what it returned.
        target: the policy's ``intended_formation()`` after acting, or None.
        next_observations, rewards, terminations, truncations, infos: the env's ``step`` output.
        policy_s: the policy's ``act`` time, s.
    """

    index: int
    observations: dict[str, np.ndarray]
    actions: dict[str, np.ndarray]
    target: dict | None
    next_observations: dict[str, np.ndarray]
    rewards: dict[str, float]
    terminations: dict[str, bool]
    truncations: dict[str, bool]
    infos: dict[str, dict]
    policy_s: float


@dataclass
class Episode:
    """The outcome of :func:`rollout`.

    Attributes:
        metrics: the env's episode metrics (``infos[agent]["episode"]`` of the last step, without
            the per-robot ``r``/``l``/``t``), or ``{}`` when a hook ended the rollout early.
        formations: the policy's ``formation_history()`` if it reports one, else the shapes the
            env saw the team hold (``metrics["formations"]``).
        policy_formations: the policy's ``formation_history()``, or None if it reports none.
        steps: env steps taken.
        policy_s: ``(steps,)`` the policy's ``act`` time per step, s.
        infos: the last step's infos.
        ended: the env ended the episode (False: a hook stopped it).
    """

    metrics: dict[str, Any]
    formations: list[str]
    policy_formations: list[str] | None
    steps: int
    policy_s: np.ndarray
    infos: dict[str, dict] = field(repr=False)
    ended: bool

    @property
    def policy_ms_mean(self) -> float:
        return 1000.0 * float(np.mean(self.policy_s)) if len(self.policy_s) else float("nan")

    @property
    def policy_ms_p95(self) -> float:
        return 1000.0 * float(np.percentile(self.policy_s, 95)) if len(self.policy_s) else float("nan")


def _optional(policy: Any, name: str) -> Any:
    fn = getattr(policy, name, None)
    return fn() if callable(fn) else None


def rollout(env: Any, policy: Any, seed: int | None = None, hooks: Iterable[Any] = (), options: dict | None = None) -> Episode:
    """Run one episode of ``policy`` in ``env`` (a :class:`~deform_env.env.FormationParallelEnv`).

    Args:
        env: the env; it is reset here.
        policy: any object with ``reset(spec, seed)`` and ``act(obs)`` (:class:`~deform_env.policy.Policy`).
        seed: the seed of both resets.
        hooks: objects with ``on_reset`` / ``on_step`` / ``on_end`` (see the module docstring).
        options: ``env.reset`` options.
    """
    hooks = list(hooks)
    obs, infos = env.reset(seed=seed, options=options)
    policy.reset(env.team_spec, seed=seed)
    for h in hooks:
        if hasattr(h, "on_reset"):
            h.on_reset(env, obs, infos)
    times: list[float] = []
    ended = True
    while env.agents:
        t0 = time.perf_counter()
        actions = policy.act(obs)
        dt = time.perf_counter() - t0
        times.append(dt)
        target = _optional(policy, "intended_formation")
        if target:
            env.set_intended_formation(target.get("positions"), target.get("name"), target.get("modes"))
        else:
            env.set_intended_formation(None)
        nxt, rew, term, trunc, infos = env.step(actions)
        step = Step(env.steps, obs, actions, target or None, nxt, rew, term, trunc, infos, dt)
        stop = [bool(h.on_step(env, step)) for h in hooks if hasattr(h, "on_step")]
        obs = nxt
        if any(stop) and env.agents:
            ended = False
            break
    last = next(iter(infos.values()), {}) if infos else {}
    metrics = {k: v for k, v in last.get("episode", {}).items() if k not in ("r", "l", "t")}
    history = _optional(policy, "formation_history")
    history = None if history is None else list(history)
    formations = history if history is not None else list(metrics.get("formations", []))
    ep = Episode(metrics, formations, history, int(env.steps), np.asarray(times), infos, ended)
    for h in hooks:
        if hasattr(h, "on_end"):
            h.on_end(env, ep)
    return ep


class RenderFrames:
    """A hook that keeps ``env.render()`` frames: the first and every ``every``-th step, and the last.

    The env needs ``render_mode="rgb_array"``.  ``frames`` holds ``uint8 (H, W, 3)`` arrays.
    """

    def __init__(self, every: int = 5) -> None:
        self.every = max(1, int(every))
        self.frames: list[np.ndarray] = []

    def on_step(self, env: Any, step: Step) -> None:
        if step.index % self.every == 1 or self.every == 1 or not env.agents:
            self.frames.append(env.render())


class RecordTeam:
    """A hook that records every live robot's observation and the action it was given (imitation).

    After the episode: ``obs (T*N, obs_size) float32``, ``actions (T*N, 2) float32`` (clipped to
    [-1, 1]) and ``index (T*N,) int16`` (the robot's index), step by step in agent order.
    """

    def __init__(self) -> None:
        self._obs: list[np.ndarray] = []
        self._act: list[np.ndarray] = []
        self._idx: list[int] = []

    def on_step(self, env: Any, step: Step) -> None:
        for i, a in enumerate(env.possible_agents):
            if a in step.observations and a in step.actions:
                self._obs.append(step.observations[a])
                self._act.append(np.clip(np.asarray(step.actions[a], np.float32), -1.0, 1.0))
                self._idx.append(i)

    def arrays(self) -> dict[str, np.ndarray]:
        """``{"obs", "actions", "index"}`` as described in the class docstring."""
        return {"obs": np.asarray(self._obs, np.float32), "actions": np.asarray(self._act, np.float32), "index": np.asarray(self._idx, np.int16)}


class RecordActions:
    """A hook that keeps each step's actions as one float32 ``(N_live, 2)`` array in agent order,
    and, with ``limit``, ends the rollout after that many steps."""

    def __init__(self, limit: int | None = None) -> None:
        self.limit = limit
        self.actions: list[np.ndarray] = []

    def on_step(self, env: Any, step: Step) -> bool:
        self.actions.append(np.stack([np.asarray(step.actions[a], np.float32) for a in env.possible_agents if a in step.actions]))
        return self.limit is not None and step.index >= self.limit


class ProgressBar:
    """A hook that shows a progress bar of simulated time against the episode limit (tqdm),
    with the steps per second of the whole loop (policy, env and the other hooks)."""

    def __init__(self, desc: str = "episode", leave: bool = True) -> None:
        self.desc, self.leave = desc, leave
        self.bar: Any = None

    def on_reset(self, env: Any, obs: dict, infos: dict) -> None:
        from tqdm import tqdm

        dt = env.physics_config.dt
        self.bar = tqdm(total=round(env.max_cycles * dt, 6), desc=self.desc, unit="sim s", leave=self.leave, mininterval=0.5,
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.0f} sim s [{elapsed}<{remaining}]")

    def on_step(self, env: Any, step: Step) -> None:
        self.bar.update(env.physics_config.dt)

    def on_end(self, env: Any, episode: Episode) -> None:
        if self.bar is not None:
            self.bar.close()
