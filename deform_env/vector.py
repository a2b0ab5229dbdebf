"""``VectorFormationEnv``: B worlds of the formation env stepped together in one process.

=====================  ========================================================================
Worlds                 B copies of :class:`~deform_env.env.FormationParallelEnv` (same
                       scenario or generated family, same N), world k seeded ``seed + k``
Action                 ``Box(-1, 1, (B, N, 2), float32)``: world b's robot i at ``[b, i]``,
                       the env's normalised (speed, turn); NaN, inf or a wrong shape raise
                       ``ValueError`` naming the world and robot before anything changes
Observation            ``Box(float32, (B, N, size))``: each robot's observation vector of
                       :class:`~deform_env.observations.ObservationLayout`
Reward                 ``(B, N)`` float64, each robot's reward (team-shared by default)
Termination            ``terminations (B,)``, ``truncations (B,)``: a world's robots end
                       together
Autoreset              same step (Gymnasium ``AutoresetMode.SAME_STEP``): a world that ended is
                       reset at once, continuing its own random stream, and returns its first
                       observation; ``infos["final_obs"]`` holds the last one (``_final_obs``
                       marks the worlds), ``infos["episode"]`` the episode metrics
Arguments              ``num_envs``, ``scenario``, ``num_robots`` and every keyword of
                       :class:`~deform_env.env.FormationParallelEnv` except ``render_mode``
=====================  ========================================================================

A step is a handful of calls, whatever B is: the actions of all B x N robots are checked and
converted in one compiled call, every world's robots are driven through their pymunk spaces in
one compiled call (:func:`deform_env.physics.step_worlds`; with ``dynamics="kinematic"`` the
same robot model without pymunk, all worlds' state in shared arrays,
:class:`deform_env.kinematic.KinematicBatch`), and the rays, observations,
clearances and shape errors of all B x N robots are one compiled call
(:func:`deform_env.kernels.sense_observe_many`).  With ``threads`` > 1 both calls share the
worlds among numba's threads, each world computed as it would be alone.  What is left
per world is the episode's bookkeeping (:meth:`FormationParallelEnv.advance`), the same code
the single env ends its step with, so each world gives exactly the observations, rewards,
terminations and metrics of a :class:`FormationParallelEnv` with its seed and actions.

Infos are arrays (``(B, N)`` per robot, ``(B,)`` per world; see :meth:`VectorFormationEnv.step`),
not B x N dicts.  Sensor noise is not supported here (the single env has it).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numba
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from . import chipmunk, kernels
from .actions import _commands
from .env import FormationParallelEnv
from .kinematic import KinematicBatch
from .physics import World, step_worlds

__all__ = ["VectorFormationEnv"]


class VectorFormationEnv(gymnasium.vector.VectorEnv):
    """B formation worlds stepped together (see the module docstring).

    Args:
        num_envs: B >= 1.
        scenario: as :class:`FormationParallelEnv` (a generated family draws a new world per
            episode from each world's own seed).
        num_robots: N (default: the scenario's).
        metrics: keep every world's episode books (the single env's ``infos["episode"]``
            metrics, its ``formation`` names, ``trajectory``...).  Off, the rest of a step after
            the sensing kernel is one more compiled call for all worlds: observations, rewards,
            terminations and the formation error are the same, and an ended world's
            ``episode`` holds only ``returns``, ``l``, ``t``, ``reached_goal``, ``truncated``,
            ``collisions`` and ``success``.
        threads: threads of the pymunk driving and of the sensing kernel (the worlds are shared
            among them, and pymunk's collision handlers take the GIL in turn; the results are
            those of one thread, bit for bit; None: numba's default, every core).  One is the
            default, so that a process does not take cores it was not given; the README's
            many-worlds tables give one and two threads side by side, from the same run.
            ``deform train ppo`` uses two.
        **env_kwargs: the other arguments of :class:`FormationParallelEnv` (``dynamics``
            included: ``"kinematic"`` steps every world's physics in one compiled call without
            pymunk; see :mod:`deform_env.kinematic`).

    **Version history.**

    * 0.5.0: the first version: same-step autoreset, array infos, no sensor noise.
    * After 0.5.0: ``threads`` > 1 also drives the worlds' pymunk spaces on parallel threads
      (the same results); ``dynamics="kinematic"`` (the worlds' physics in one batch);
      ``ray_directions="rotated"`` passed through to every world; without the metrics the
      worlds' raw ranges are no longer kept (nothing read them).
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int, scenario: Any = "corridor", num_robots: int | None = None, metrics: bool = True, threads: int | None = 1,
                 **env_kwargs: Any) -> None:
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        if env_kwargs.get("render_mode") is not None:
            raise ValueError("VectorFormationEnv does not render; use FormationParallelEnv for frames")
        self.num_envs = int(num_envs)
        self.envs = [FormationParallelEnv(scenario, num_robots, **env_kwargs) for _ in range(self.num_envs)]
        e0 = self.envs[0]
        for e in self.envs[1:]:  # one guidance plan per fixed world, not one per copy
            e.guidance_cache = e0.guidance_cache
        if e0.sensors.noisy:
            raise ValueError("VectorFormationEnv does not support sensor noise (noise_std > 0); use FormationParallelEnv")
        self.num_robots = n = e0.num_robots
        self.layout = e0.layout
        # spaces: one world's (N, size) observations and (N, 2) actions, then B of them
        low, high = self._obs_bounds = e0.layout.bounds()
        self.single_observation_space = gymnasium.spaces.Box(np.tile(low, (n, 1)), np.tile(high, (n, 1)), dtype=np.float32)
        self.single_action_space = gymnasium.spaces.Box(-1.0, 1.0, (n, 2), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        self._fns = chipmunk.functions()
        self._clocks = np.zeros(self.num_envs)
        self._ev = (np.zeros((self.num_envs, n), np.int64), np.zeros((self.num_envs, n), np.int64))  # this step's events
        self._touch = np.zeros(self.num_envs, np.int64)  # each pymunk world's touching pairs (World.bind_touching)
        self._worlds: list[World] = []  # the pymunk worlds, and whether all of them take the compiled drive (set by _collect)
        self._drives_compiled = False
        self.dynamics = e0.dynamics
        self._kinematic = KinematicBatch(self.num_envs, n, self._clocks, self._ev) if self.dynamics == "kinematic" else None
        self._ready = False
        self._p: np.ndarray | None = None
        self.metrics = bool(metrics)
        self.threads = kernels.check_threads(threads)
        self._reward_w = e0.reward_config.weights()
        # the books of the metrics-off path: steps, closest shape, returns, collision events
        self._steps = np.zeros(self.num_envs, np.int64)
        self._closest = np.full(self.num_envs, -1, np.int64)
        self._returns = np.zeros((self.num_envs, n))
        self._events = np.zeros((self.num_envs, 2), np.int64)
        self._max_cycles = np.zeros(self.num_envs, np.int64)

    # ------------------------------------------------------------------------------ reset
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Reset every world: world k with ``seed + k`` (or ``seed[k]``; None continues its stream).

        Returns:
            ``(obs (B, N, size) float32, infos)``.
        """
        b = self.num_envs
        if seed is None or isinstance(seed, (int, np.integer)):
            seeds = [None if seed is None else int(seed) + k for k in range(b)]
        else:
            seeds = list(seed)
            if len(seeds) != b:
                raise ValueError(f"reset: {len(seeds)} seeds for {b} worlds")
        obs = np.empty((b, self.num_robots, self.layout.size), np.float32)
        for k, (env, s) in enumerate(zip(self.envs, seeds)):
            obs[k] = self._reset_world(k, env, s)
        self._collect()
        self._load_state(range(b))
        return obs, {}

    def _reset_world(self, k: int, env: FormationParallelEnv, seed: int | None) -> np.ndarray:
        old = getattr(env, "world", None)
        if self._kinematic is None and old is not None:  # its handlers may run when it is freed (World.unbind_touching)
            old.unbind_touching()
        o, _ = env.reset(seed=seed)
        if self._kinematic is not None:  # its state into the batch's rows (clock and events included)
            self._kinematic.bind(k, env.world)
        else:
            env.world.bind_clock(self._clocks[k : k + 1])
            env.world.bind_events(self._ev[0][k], self._ev[1][k])
            env.world.bind_touching(self._touch[k : k + 1])
        self._steps[k], self._returns[k], self._events[k] = 0, 0.0, 0
        self._closest[k] = -1 if env.log.shapes.closest is None else env.log.shapes.closest
        self._max_cycles[k] = env.max_cycles
        self._ready = False
        return np.stack([o[a] for a in env.possible_agents])

    def _collect(self) -> None:
        """The worlds' static arrays end to end (after a reset)."""
        ka = [e.kernel_arrays for e in self.envs]

        def pack(i: int) -> tuple[np.ndarray, np.ndarray]:
            parts = [x[i] for x in ka]
            off = np.zeros(len(parts) + 1, np.int64)
            np.cumsum([len(p) for p in parts], out=off[1:])
            return np.ascontiguousarray(np.concatenate(parts), dtype=np.float64), off

        self._pts, self._pts_off = pack(0)
        self._ps, _ = pack(1)
        self._segs, self._seg_off = pack(2)
        self._discs, self._disc_off = pack(3)
        self._caps, self._cap_off = pack(4)
        self._boxes, self._box_off = pack(5)
        self._bounds = np.ascontiguousarray(np.stack([x.bounds for x in ka]), dtype=np.float64)
        self._goal = np.ascontiguousarray(np.stack([x.goal for x in ka]), dtype=np.float64)
        if self._kinematic is None:
            self._worlds = [e.world for e in self.envs]
            self._drives_compiled = all(x.drives_compiled for x in self._worlds)  # stays so until the next reset
            self._addr = (
                np.array([e.world.addresses[0] for e in self.envs], np.int64),
                np.concatenate([e.world.addresses[1] for e in self.envs]),
                np.concatenate([e.world.addresses[2] for e in self.envs]),
            )
        self._ready = True

    def _load_state(self, worlds) -> None:
        """The per-robot state (poses, arc lengths) of ``worlds`` (indices) from their envs, after a reset."""
        n = self.num_robots
        if self._p is None:
            self._p = np.zeros((self.num_envs * n, 2))
            self._h = np.zeros(self.num_envs * n)
            self._s = np.zeros(self.num_envs * n)
        for k in worlds:
            e, r = self.envs[k], slice(k * n, (k + 1) * n)
            self._p[r], self._h[r] = e.pose
            self._s[r] = e.arc_lengths

    # ------------------------------------------------------------------------------ step
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """One control step of every world.

        Args:
            actions: ``(B, N, 2)`` normalised actions (out-of-range values are clipped and counted).

        Returns:
            ``(obs (B, N, size) float32, rewards (B, N), terminations (B,), truncations (B,), infos)``;
            ``infos`` holds ``clearance``, ``robot_clearance`` (m), ``arrived``, ``in_contact``,
            ``collisions_obstacle``, ``collisions_robot``, ``action_clipped``, ``obs_clipped``
            (``(B, N)`` each), ``formation_error`` ``(B,)`` (m), ``reward_terms`` ``(B, 5, N)``,
            and for the worlds that ended ``final_obs`` ``(B, N, size)``, ``episode`` ``(B,)``
            (each ended world's metrics dict — the single env's, with ``returns``, each robot's
            return, for its ``r`` — None elsewhere) with the masks ``_final_obs``,
            ``_episode``.
        """
        if self._p is None:
            raise RuntimeError("step() before reset()")
        b, n, e0 = self.num_envs, self.num_robots, self.envs[0]
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (b, n, 2):
            raise ValueError(f"actions must have shape ({b}, {n}, 2), got {a.shape}")
        a = np.ascontiguousarray(a.reshape(b * n, 2))
        finite, v, w, clipped = _commands(a, float(e0.robot.v_max), float(e0.robot.w_max))
        if not finite:
            k = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
            raise ValueError(f"actions[{k // n}, {k % n}] (world {k // n}, robot_{k % n}) contains NaN or inf: {a[k].tolist()}")
        if not self._ready:
            self._collect()
        kin = self._kinematic
        worlds = self._worlds
        if kin is not None:
            statics = (self._caps, self._cap_off, self._boxes, self._box_off, self._bounds)
            if self.threads == 1 or b == 1:
                kin.step(v, w, statics)
            else:
                with kernels.numba_threads(self.threads):
                    kin.step(v, w, statics, parallel=True)
        elif self.threads == 1 or b == 1:  # one world: no threads to share it among
            step_worlds(worlds, v, w, self._addr, self._clocks, self._ev, compiled=self._drives_compiled)
        else:
            with kernels.numba_threads(self.threads):
                step_worlds(worlds, v, w, self._addr, self._clocks, self._ev, parallel=True, compiled=self._drives_compiled)
        if kin is None and not self._drives_compiled:  # a world stepped in Python validates its bodies
            self._drives_compiled = all(x.drives_compiled for x in worlds)
        ev_o, ev_r = self._ev[0].copy(), self._ev[1].copy()
        if kin is not None:
            p1, h1 = kin.poses()
        elif chipmunk.AVAILABLE:
            p1, h1 = chipmunk.poses(self._fns, self._addr[1])
        else:
            poses = [x.pose() for x in worlds]
            p1, h1 = np.concatenate([q[0] for q in poses]), np.concatenate([q[1] for q in poses])
        g, se = e0.guidance_config, e0.sensors
        lo, hi = self._obs_bounds
        args = (
            self._p, self._h, p1, h1, e0.physics_config.dt, self._s, self._pts, self._ps, self._pts_off, g.window_back, g.window_ahead,
            g.lookahead, se.offsets, se.rotation, self._segs, self._seg_off, self._discs, self._disc_off, self._caps, self._cap_off, self._boxes,
            self._box_off, self._bounds, self._goal, e0.robot.radius, se.range_max, se.n_lidar, se.limits, se.no_return, lo, hi,
            e0.layout.lidar_rays > 0, e0.layout.depth_rays > 0, e0.library.slot_array, n, self.metrics,  # the ranges: for the episode books only
        )
        if self.threads == 1 or b == 1:
            out = kernels.sense_observe_many(*args)
        else:
            with kernels.numba_threads(self.threads):
                out = kernels.sense_observe_many_parallel(*args, 8 * numba.get_num_threads())
        vel, s, look, ranges, obs, ob_clip, clear, clear_r, gd, heading, errors = out
        self._last_gd = gd.reshape(b, n)
        if self.metrics:
            rewards, terms, form_err, terminated, truncated, contact, episodes = self._advance_each(
                v, w, clipped, (ev_o, ev_r), p1, h1, vel, s, look, ranges, obs, ob_clip, clear, clear_r, gd, heading, errors)
        else:
            rewards, terms, form_err, terminated, truncated = kernels.finish_many(
                self._reward_w, e0.reward_config.per_robot, self._s, s, gd, errors, self._closest, self._steps, ev_o, ev_r, self._events,
                e0.goal_radius, e0.terminate_on_collision, self._max_cycles, self._returns,
            )
            if kin is not None:
                contact = kin.contact()
            else:
                contact = np.zeros((b, n), bool)
                for k in np.flatnonzero(self._touch).tolist():  # the worlds with a touching pair only
                    contact[k] = np.logical_or(*worlds[k].in_contact())
            episodes = [None] * b
            for k in np.flatnonzero(terminated | truncated).tolist():
                episodes[k] = self._light_episode(k, terminated[k], truncated[k])
        self._p, self._h, self._s = p1, h1, s
        obs = obs.reshape(b, n, -1)
        infos: dict[str, Any] = {
            "clearance": clear.reshape(b, n),
            "robot_clearance": clear_r.reshape(b, n),
            "arrived": (gd <= e0.goal_radius).reshape(b, n),
            "in_contact": contact,
            "collisions_obstacle": ev_o,
            "collisions_robot": ev_r,
            "action_clipped": clipped.reshape(b, n),
            "obs_clipped": ob_clip.reshape(b, n),
            "formation_error": form_err,
            "reward_terms": terms,
        }
        done = terminated | truncated
        if done.any():
            infos["final_obs"] = obs.copy()
            infos["_final_obs"] = done.copy()
            infos["episode"] = np.empty(b, dtype=object)
            infos["episode"][:] = episodes
            infos["_episode"] = done.copy()
            ended = [int(k) for k in np.flatnonzero(done)]
            for k in ended:
                obs[k] = self._reset_world(k, self.envs[k], None)
            self._collect()
            self._load_state(ended)
        return obs, rewards, terminated, truncated, infos

    def _advance_each(self, v, w, clipped, ev, p1, h1, vel, s, look, ranges, obs, ob_clip, clear, clear_r, gd, heading, errors) -> tuple:
        """The metrics-on rest of a step: each world's :meth:`FormationParallelEnv.advance`."""
        b, n = self.num_envs, self.num_robots
        rewards = np.empty((b, n))
        terms = np.empty((b, 5, n))
        terminated = np.zeros(b, bool)
        truncated = np.zeros(b, bool)
        contact = np.zeros((b, n), bool)
        form_err = np.empty(b)
        episodes: list[dict | None] = [None] * b
        for k, env in enumerate(self.envs):
            r = slice(k * n, (k + 1) * n)
            res = env.advance(
                v[r], w[r], clipped[r], (ev[0][k], ev[1][k]), (p1[r], h1[r]), (vel[r], s[r], look[r], ranges[r]),
                (obs[r], ob_clip[r], clear[r], clear_r[r], gd[r], heading[k], errors[k]),
            )
            rewards[k], terms[k] = res.rewards, res.terms
            terminated[k], truncated[k] = res.terminated, res.truncated
            contact[k] = res.facts["contact"]
            form_err[k] = res.facts["formation_error"]
            if res.episode is not None:  # with the robots' returns and SB3's l, t, as each robot's info["episode"] has them
                episodes[k] = {**res.episode, "returns": env.log.returns.tolist(), "l": int(env.steps), "t": res.episode["time"]}
        return rewards, terms, form_err, terminated, truncated, contact, episodes

    def _light_episode(self, k: int, terminated: bool, truncated: bool) -> dict:
        """An ended world's ``episode`` without the metrics (see ``metrics``)."""
        env = self.envs[k]
        obstacle, robot = int(self._events[k, 0]), int(self._events[k, 1] // 2)
        steps = int(self._steps[k])
        reached = bool(terminated and np.all(self._last_gd[k] <= env.goal_radius))
        return {
            "returns": self._returns[k].tolist(), "l": steps, "t": round(steps * env.physics_config.dt, 6), "reached_goal": reached,
            "truncated": bool(truncated), "collisions": obstacle + robot, "success": bool(reached and obstacle + robot == 0 and not truncated),
        }

    # ------------------------------------------------------------------------------ extras
    @property
    def team_spec(self):
        """The :class:`~deform_env.spec.TeamSpec` of the worlds (world 0's, after a reset)."""
        return self.envs[0].team_spec

    def close(self, **kwargs: Any) -> None:
        for e in self.envs:
            e.close()
        self.closed = True
