"""An SB3 ``VecEnv`` over copies of the PettingZoo parallel env: one slot per robot.

Parameter sharing, the standard recipe: every robot of every env copy is one slot of the vector
env, so one network acts for all of them and learns from all their experience.
``num_envs = copies x N``; slot ``k * N + i`` is robot i of copy k.

===============  ==========================================================================
Observation      ``Box(float32, (F,))``: the robot's features (``features``: a feature map of
                 :mod:`deform_policies.features`, ``ego-v1`` by default; one map per copy,
                 reset with its episode)
Action           ``Box(-1, 1, (2,), float32)``: the env's normalised (speed, turn rate)
Reward           the env's reward for that robot (team-shared by default)
Done             a copy's episode ended (all its robots end together); the copy resets at
                 once and ``infos[slot]["terminal_observation"]`` holds the last features
Info             ``TimeLimit.truncated``, and ``episode`` (the env's metrics) plus SB3's
                 ``{"r", "l"}`` episode record on the last step
===============  ==========================================================================

:class:`VectorVecEnv` is the same adapter over :class:`deform_env.vector.VectorFormationEnv`:
the B worlds step together in this process (one compiled call for all rays and observations,
the features of all B x N robots in one numpy call), with the same slots, seeds, observations,
rewards, dones and episode records as ``PettingZooVecEnv`` with ``copies = B`` (tested), and
``metrics=False`` by default (an episode record then has ``r``, ``l``, ``t``, ``success``,
``reached_goal``, ``truncated`` and ``collisions``; ``metrics=True`` gives all the env's).

Seeding: ``PettingZooVecEnv(..., seed=s)`` or SB3's ``venv.seed(s)`` (``PPO(seed=s)`` calls it)
gives copy k the seed ``s + k`` at the next reset; later episodes continue each copy's own
random stream, so a seeded adapter replays bit for bit.  ``subprocess=True`` runs each copy in
its own process (``multiprocessing`` pipes), the same results as in-process.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from deform_env.env import FormationParallelEnv
from deform_env.parallel import single_threaded_libraries
from deform_env.vector import VectorFormationEnv
from deform_policies.features import FEATURES, FeatureMap, feature_map, feature_size

__all__ = ["TeamCopy", "PettingZooVecEnv", "VectorVecEnv", "make_vec_env"]


class TeamCopy:
    """One env copy: steps the team with an ``(N, 2)`` action array, returns features.

    Args:
        env_kwargs: arguments of :class:`FormationParallelEnv` (``scenario``, ``num_robots``...).
        features: the feature map (:data:`~deform_policies.features.FEATURE_MAPS`).
    """

    def __init__(self, env_kwargs: dict[str, Any], features: str = FEATURES) -> None:
        self.env = FormationParallelEnv(**env_kwargs)
        self.agents = list(self.env.possible_agents)
        self.features = features
        self.fmap: FeatureMap | None = None
        self.ret = 0.0
        self.length = 0

    def spaces(self) -> tuple[int, int]:
        self.env.reset(seed=0)
        feature_map(self.features, self.env.team_spec)  # an unknown name fails here, at construction
        return self.env.num_robots, feature_size(self.env.team_spec)

    def _features(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.fmap(np.stack([obs[a] for a in self.agents]), np.arange(len(self.agents)))

    def reset(self, seed: int | None) -> np.ndarray:
        obs, _ = self.env.reset(seed=seed)
        self.ret, self.length = 0.0, 0
        self.fmap = feature_map(self.features, self.env.team_spec)
        return self._features(obs)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool, list[dict]]:
        acts = {a: actions[i] for i, a in enumerate(self.agents)}
        obs, rew, term, trunc, infos = self.env.step(acts)
        r = np.array([rew[a] for a in self.agents], np.float32)
        self.ret += float(r.mean())
        self.length += 1
        done = bool(any(term.values()) or any(trunc.values()))
        truncated = bool(any(trunc.values()) and not any(term.values()))
        out = [{"TimeLimit.truncated": truncated} for _ in self.agents]
        feats = self._features(obs)
        if done:
            ep = infos[self.agents[0]].get("episode", {})
            for i, info in enumerate(out):
                info["terminal_observation"] = feats[i]
                info["episode"] = {"r": self.ret, "l": self.length, **{k: v for k, v in ep.items() if not isinstance(v, list)}}
            feats = self.reset(None)
        return feats, r, done, out


def _worker(remote, env_kwargs: dict[str, Any], features: str) -> None:  # pragma: no cover - runs in a child process
    copy = TeamCopy(env_kwargs, features)
    while True:
        cmd, arg = remote.recv()
        if cmd == "spaces":
            remote.send(copy.spaces())
        elif cmd == "reset":
            remote.send(copy.reset(arg))
        elif cmd == "step":
            remote.send(copy.step(arg))
        elif cmd == "get_attr":
            remote.send(getattr(copy.env, arg))
        elif cmd == "close":
            copy.env.close()
            remote.close()
            return


class _Remote:
    """A :class:`TeamCopy` in a child process (same interface)."""

    def __init__(self, env_kwargs: dict[str, Any], ctx, features: str = FEATURES) -> None:
        self.remote, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker, args=(child, env_kwargs, features), daemon=True)
        self.proc.start()
        child.close()

    def call(self, cmd: str, arg: Any = None) -> Any:
        self.remote.send((cmd, arg))
        return self.remote.recv()

    def send(self, cmd: str, arg: Any = None) -> None:
        self.remote.send((cmd, arg))

    def recv(self) -> Any:
        return self.remote.recv()


class _RobotSlots(VecEnv):
    """What both adapters share: one slot per robot, ``copies`` teams (or worlds) of
    ``num_robots`` slots each, slot ``i`` belonging to team ``i // num_robots``."""

    copies: int
    num_robots: int

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds for the next reset: team k gets ``seed + k`` (all its slots report it)."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._seeds = [seed + k for k in range(self.copies) for _ in range(self.num_robots)]
        return self._seeds

    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions, np.float32)
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {a.shape}")
        self._actions = a.reshape(self.copies, self.num_robots, 2)

    def _copy_of(self, indices: VecEnvIndices) -> list[int]:
        idx = range(self.num_envs) if indices is None else ([indices] if isinstance(indices, int) else indices)
        return [i // self.num_robots for i in idx]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False] * len(self._copy_of(indices))


class PettingZooVecEnv(_RobotSlots):
    """The parameter-sharing vector env (see the module docstring).

    Args:
        env_kwargs: arguments of :class:`FormationParallelEnv` for every copy.
        copies: number of env copies.
        seed: seed of copy 0 at the first reset (copy k gets ``seed + k``); None: unseeded.
        subprocess: run each copy in a child process.
        start_method: ``multiprocessing`` start method for the children (default: ``forkserver``
            where available, else ``spawn``).
        features: the feature map (:data:`~deform_policies.features.FEATURE_MAPS`).
    """

    def __init__(self, env_kwargs: dict[str, Any] | None = None, copies: int = 1, seed: int | None = None, subprocess: bool = False, start_method: str | None = None,
                 features: str = FEATURES) -> None:
        if copies < 1:
            raise ValueError(f"copies must be >= 1, got {copies}")
        self.env_kwargs = dict(env_kwargs or {})
        self.copies = copies
        self.features = features
        if subprocess:
            single_threaded_libraries()  # each copy is one single-threaded process
            ctx = mp.get_context(start_method or ("forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"))
            self._remotes = [_Remote(self.env_kwargs, ctx, features) for _ in range(copies)]
            self._local: list[TeamCopy] = []
            n, f = self._remotes[0].call("spaces")
            for r in self._remotes[1:]:
                r.call("spaces")
        else:
            self._remotes = []
            self._local = [TeamCopy(self.env_kwargs, features) for _ in range(copies)]
            n, f = self._local[0].spaces()
            for c in self._local[1:]:
                c.spaces()
        self.num_robots = n
        obs_space = gym.spaces.Box(-np.inf, np.inf, (f,), np.float32)
        act_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        super().__init__(copies * n, obs_space, act_space)
        if seed is not None:
            self.seed(seed)
        self._actions: np.ndarray | None = None

    # -------------------------------------------------------------------------- VecEnv API
    def reset(self) -> np.ndarray:
        seeds = [self._seeds[k * self.num_robots] for k in range(self.copies)]
        if self._remotes:
            for r, s in zip(self._remotes, seeds):
                r.send("reset", s)
            feats = [r.recv() for r in self._remotes]
        else:
            feats = [c.reset(s) for c, s in zip(self._local, seeds)]
        self._reset_seeds()
        self._reset_options()
        return np.concatenate(feats)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        if self._remotes:
            for r, a in zip(self._remotes, self._actions):
                r.send("step", a)
            results = [r.recv() for r in self._remotes]
        else:
            results = [c.step(a) for c, a in zip(self._local, self._actions)]
        self._actions = None
        obs = np.concatenate([r[0] for r in results])
        rew = np.concatenate([r[1] for r in results])
        dones = np.repeat([r[2] for r in results], self.num_robots)
        infos = [info for r in results for info in r[3]]
        return obs, rew, dones, infos

    def close(self) -> None:
        for r in self._remotes:
            r.send("close")
            r.proc.join(timeout=5)
        for c in self._local:
            c.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        if attr_name == "render_mode":
            return [None] * len(self._copy_of(indices))
        if self._remotes:
            return [self._remotes[k].call("get_attr", attr_name) for k in self._copy_of(indices)]
        return [getattr(self._local[k].env, attr_name) for k in self._copy_of(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise NotImplementedError("PettingZooVecEnv copies are configured through env_kwargs")

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        raise NotImplementedError("PettingZooVecEnv does not forward method calls")

    def team_spec(self):
        """The :class:`TeamSpec` of the copies (from a fresh env, since copies may be remote)."""
        env = FormationParallelEnv(**self.env_kwargs)
        env.reset(seed=0)
        return env.team_spec


class VectorVecEnv(_RobotSlots):
    """The parameter-sharing vector env over :class:`VectorFormationEnv` (see the module docstring).

    Args:
        env_kwargs: arguments of :class:`FormationParallelEnv` for every world.
        copies: number of worlds B.
        seed: seed of world 0 at the first reset (world k gets ``seed + k``); None: unseeded.
        metrics: keep the worlds' episode metrics (see :class:`VectorFormationEnv`).
        features: the feature map (:data:`~deform_policies.features.FEATURE_MAPS`; one per world,
            reset with its episode; ego-v1 is computed for all B x N robots in one call).
        threads: threads of the worlds' compiled step (:class:`VectorFormationEnv`'s ``threads``;
            the worlds are shared among them, with the same results as one thread).
    """

    def __init__(self, env_kwargs: dict[str, Any] | None = None, copies: int = 1, seed: int | None = None, metrics: bool = False,
                 features: str = FEATURES, threads: int | None = 1) -> None:
        if copies < 1:
            raise ValueError(f"copies must be >= 1, got {copies}")
        self.env_kwargs = dict(env_kwargs or {})
        self.copies = copies
        kw = dict(self.env_kwargs)
        scenario, n = kw.pop("scenario", "corridor"), kw.pop("num_robots", None)
        self.venv = VectorFormationEnv(copies, scenario=scenario, num_robots=n, metrics=metrics, threads=threads, **kw)
        self.venv.reset(seed=0)  # the spaces, as PettingZooVecEnv's copies do it
        self.num_robots = n = self.venv.num_robots
        self.spec = self.venv.team_spec
        self.features = features
        self._maps = [feature_map(features, self.spec) for _ in range(copies)]
        obs_space = gym.spaces.Box(-np.inf, np.inf, (feature_size(self.spec),), np.float32)
        act_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        super().__init__(copies * n, obs_space, act_space)
        self._ret = np.zeros(copies)
        self._len = np.zeros(copies, np.int64)
        if seed is not None:
            self.seed(seed)
        self._actions: np.ndarray | None = None

    def _stateless(self) -> bool:
        return type(self._maps[0]) is FeatureMap

    def _features(self, obs: np.ndarray) -> np.ndarray:
        """Features ``(B N, F)`` of observations ``(B, N, obs_size)`` (one step of every world)."""
        if self._stateless():  # all worlds in one call
            return self._maps[0](obs.reshape(-1, obs.shape[-1]), np.tile(np.arange(self.num_robots), len(obs)))
        idx = np.arange(self.num_robots)
        return np.concatenate([m(o, idx) for m, o in zip(self._maps, obs)])

    # -------------------------------------------------------------------------- VecEnv API
    def reset(self) -> np.ndarray:
        seeds = [self._seeds[k * self.num_robots] for k in range(self.copies)]
        obs, _ = self.venv.reset(seed=seeds)
        self._ret[:], self._len[:] = 0.0, 0
        for m in self._maps:
            m.reset()
        self._reset_seeds()
        self._reset_options()
        return self._features(obs)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        obs, rew, term, trunc, info = self.venv.step(self._actions)
        self._actions = None
        n = self.num_robots
        r = rew.astype(np.float32)
        self._ret += r.mean(axis=1)
        self._len += 1
        done = term | trunc
        infos: list[dict] = [{"TimeLimit.truncated": False} for _ in range(self.num_envs)]
        if not done.any():
            feats = self._features(obs)
        elif self._stateless():
            feats, final = self._features(obs), self._features(info["final_obs"])
        else:  # an ended world's map sees its last step, then starts the next episode on the reset observation
            idx, parts, final = np.arange(n), [], np.zeros((self.num_envs, self.observation_space.shape[0]), np.float32)
            for k, m in enumerate(self._maps):
                if done[k]:
                    final[k * n : (k + 1) * n] = m(info["final_obs"][k], idx)
                    m.reset()
                parts.append(m(obs[k], idx))
            feats = np.concatenate(parts)
        if done.any():
            for k in np.flatnonzero(done):
                k = int(k)
                ep = dict(info["episode"][k])
                returns = ep.pop("returns")
                # the record PettingZooVecEnv gives: r and l first, then the env's robot_0 record without its lists
                ep = {**{key: v for key, v in ep.items() if key not in ("l", "t")}, "r": returns[0], "l": ep["l"], "t": ep["t"]}
                record = {"r": float(self._ret[k]), "l": int(self._len[k]), **{key: v for key, v in ep.items() if not isinstance(v, list)}}
                for i in range(k * n, (k + 1) * n):
                    infos[i] = {"TimeLimit.truncated": bool(trunc[k] and not term[k]), "terminal_observation": final[i], "episode": dict(record)}
                self._ret[k], self._len[k] = 0.0, 0
        return feats, r.reshape(-1), np.repeat(done, n), infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        if attr_name == "render_mode":
            return [None] * len(self._copy_of(indices))
        return [getattr(self.venv.envs[k], attr_name) for k in self._copy_of(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise NotImplementedError("VectorVecEnv worlds are configured through env_kwargs")

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        raise NotImplementedError("VectorVecEnv does not forward method calls")

    def team_spec(self):
        """The :class:`TeamSpec` of the worlds."""
        return self.spec


def make_vec_env(scenario: Any = "random_corridor", num_robots: int | None = None, copies: int = 4, seed: int | None = 0, subprocess: bool = False,
                 features: str = FEATURES, **env_kwargs: Any) -> PettingZooVecEnv:
    """The adapter for ``scenario`` (a built-in name, generated family or file)."""
    kw: dict[str, Any] = {"scenario": scenario, **env_kwargs}
    if num_robots is not None:
        kw["num_robots"] = num_robots
    return PettingZooVecEnv(kw, copies=copies, seed=seed, subprocess=subprocess, features=features)

