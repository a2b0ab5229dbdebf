"""``FormationParallelEnv``: a team of unicycle robots in a confined 2-D world (PettingZoo parallel).

=====================  ========================================================================
Agents                 ``robot_0`` ... ``robot_{N-1}``, N from 2 up (15 tested); all end together
Action (each robot)    ``Box(-1, 1, (2,), float32)``: ``a[0]`` maps affinely to the forward speed
                       v in [0, v_max] (0.22 m/s), ``a[1]`` to the turn rate w in
                       [-w_max, w_max] (1.5 rad/s) (:mod:`deform_env.actions`).  Out-of-range
                       values are clipped and counted (``infos[agent]["action_clipped"]``); NaN,
                       inf, a wrong shape, a missing or an unknown agent raise ``ValueError``
                       before anything changes.
Observation            ``Box(float32)`` of :class:`~deform_env.observations.ObservationLayout`:
                       own pose and velocity, teammates' poses and velocities (the broadcast),
                       look-ahead point and goal (world and body frame), lidar and depth ranges.
State (``state()``)    x, y, heading, v, w of every robot, then the goal and the elapsed fraction
                       of ``max_cycles``: ``Box(float32, (5N + 3,))``
Reward                 team-shared progress, formation, collision, goal and time terms
                       (:mod:`deform_env.rewards`)
Import                 ``deform_env.parallel_env(scenario=..., num_robots=...)``,
                       ``pettingzoo.make("parallel", "deform/Corridor-v0")``
=====================  ========================================================================

The env is a thin orchestration: the scenario (:mod:`.scenarios`) gives the world, pymunk
(:mod:`.physics`) moves the robots, :mod:`.sensors` casts the rays, :mod:`.guidance` gives the
known global path, :mod:`.observations` packs the vectors, :mod:`.rewards` scores the step and
:mod:`.episode` keeps the episode's books.  All randomness (generated worlds, start
perturbation, sensor noise) comes from the generator seeded by ``reset(seed=...)``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from . import kernels
from .actions import commands
from .episode import EpisodeLog
from .formations import FormationLibrary
from .geometry import ObstacleSet
from .guidance import GuidanceConfig, GuidancePath, OccupancyGrid, plan_path
from .infos import LazyInfos, build_infos
from .kinematic import KinematicWorld
from .observations import POSITION_LIMIT, SPEED_LIMIT, TURN_LIMIT, ObservationLayout
from .physics import PhysicsConfig, RobotConfig, World
from .rewards import RewardConfig
from .scenarios import Scenario, ScenarioError, ScenarioSource, place_team
from .sensors import DepthCamera, DepthCameraConfig, Lidar, LidarConfig, SensorSuite
from .spec import TeamSpec

__all__ = ["FormationParallelEnv", "KernelArrays", "StepResult"]

#: no formation: the observation kernel computes no shape error (the closest shape is found apart)
_NO_CANDIDATES = np.zeros(0, np.int64)


#: the dynamics a world can be stepped with (the ``dynamics`` argument)
DYNAMICS = ("pymunk", "kinematic")


class KernelArrays(NamedTuple):
    """One world's static arrays as the compiled kernels take them (:mod:`deform_env.kernels`).

    Attributes:
        path_table: ``(K, 6)`` the guidance polyline's table (:attr:`~deform_env.guidance.GuidancePath.table`:
            each vertex and its segment), m; path_s: ``(K,)`` its arc lengths, m.
        segments, discs: the ray-cast primitives ``(S, 4)``, ``(D, 3)``; capsules, boxes: the
            solids ``(C, 5)``, ``(B, 6)`` (:class:`~deform_env.geometry.ObstacleSet`).
        bounds: ``(2, 2)`` the bounds rectangle, m; goal: ``(2,)`` the team goal, m.
    """

    path_table: np.ndarray
    path_s: np.ndarray
    segments: np.ndarray
    discs: np.ndarray
    capsules: np.ndarray
    boxes: np.ndarray
    bounds: np.ndarray
    goal: np.ndarray


class StepResult(NamedTuple):
    """One world's step as arrays (:meth:`FormationParallelEnv.advance`).

    Attributes:
        obs: ``(N, size)`` float32 observations; obs_clipped: ``(N,)`` values clipped per robot.
        rewards: ``(N,)``; terms: ``(5, N)`` the reward terms in the order of
            :data:`deform_env.rewards.TERMS`.
        terminated, truncated: the episode's end (all robots together).
        facts: contact, clearances, goal distances (``(N,)`` arrays), formation name and error.
        episode: the episode metrics on the last step, else None.
    """

    obs: np.ndarray
    obs_clipped: np.ndarray
    rewards: np.ndarray
    terms: np.ndarray
    terminated: bool
    truncated: bool
    facts: dict
    episode: dict | None


class FormationParallelEnv(ParallelEnv):
    """The DEFORM formation environment.

    **Starting state.**  The scenario's team formation (``team.formation``, default the widest
    library shape) is placed at its start pose, each robot then perturbed uniformly by up to
    ``start_noise`` m in x and y and ``heading_noise_deg`` in heading, drawn from the reset
    seed (a robot whose perturbed start would touch something keeps its nominal one).  Every
    robot starts at rest.  A generated family (``random_corridor``, ``random_forest``,
    ``random_maze``, ``random_funnel``) draws a new world from the same seed.

    **Episode end.**  Termination when every robot is within ``goal_radius`` of the goal (or,
    with ``terminate_on_collision=True``, at the first collision event); truncation after
    ``max_cycles`` control steps of 0.1 s (per-scenario default).  All robots end together, and
    on the last step every ``infos[agent]`` carries ``"episode"``, the metrics of
    :mod:`deform_env.episode` (with SB3's ``r``, ``l``, ``t`` record).

    **Arguments.**

    Args:
        scenario: built-in name, generated family, path to a scenario file, dict or ``Scenario``.
        num_robots: team size (default: the scenario's).
        max_cycles: episode length in control steps (default: the scenario's).
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        robot: robot radius and limits.
        physics: control period and sub-steps.
        lidar: lidar configuration.
        depth: depth-camera configuration.
        guidance: global-path settings.
        rewards: reward weights.
        goal_radius: arrival radius, m (default: circumradius of the widest formation + 0.3).
        terminate_on_collision: end the episode at the first collision.
        scenario_kwargs: parameters of a generated family (``min_width``...).
        library: formation library (default: the authors' generator for N robots).
        draw_rays: draw sensor rays when rendering.
        camera: ``"world"`` (the whole world) or ``"follow"`` (the team, moving smoothly, with an
            inset map of the world) for rendered frames.
        render_size: ``(width, height)`` of rendered frames, pixels.
        trail_s: length of the robots' trails in rendered frames, s.
        threads: numba threads of a step (1: one, the default, so that a process does not take
            cores it was not given).  With 2 or more, the closest library shape (the
            ``formation`` info and the formation error) and the ray cast are shared among that
            many threads, one piece of work each (:func:`deform_env.kernels.sense_closest`);
            every value is the same bit for bit.  Meant for large teams, whose label-free
            assignments are dear (N = 50); for N = 4 the threads' start-up costs about as much
            as it saves.  On the 2-core machine of the README's throughput runs it did not beat
            one thread at N = 50 on the defaults in any run since its ``run15.json``, and with
            another process busy on one of the two cores it was half as fast: measure it on
            your cores before you use it.
        dynamics: ``"pymunk"`` (the default: :class:`deform_env.physics.World`) or ``"kinematic"``
            (:class:`deform_env.kinematic.KinematicWorld`: the same robot model in one compiled
            kernel: pymunk's poses bit for bit until the first contact, close to them after it;
            faster, most for large teams).
        lazy_infos: build each step's ``infos`` when something first reads them
            (:class:`deform_env.infos.LazyInfos`, a ``dict`` subclass with the same dicts and
            values) instead of at once.  At N = 50 building them takes about a tenth of a step,
            which a training loop that never reads them need not pay.  Off by default, so that
            ``infos`` stays a plain ``dict``.
        ray_directions: ``"exact"`` (the default) or ``"rotated"``: each ray's direction as
            the heading's cosine and sine turned by the ray offset's, instead of the cosine and
            sine of their rounded sum (:data:`deform_env.sensors.RAY_DIRECTIONS`).  The ranges
            differ by rounding only, and the C library's trigonometry, 272 calls per robot with
            both sensors, is skipped.
        start_noise: each robot's start position is perturbed uniformly by up to this much in x
            and y (m), drawn from the reset seed, so seeded runs of a fixed scenario differ as
            repeated runs of a real experiment do (0 = the exact layout).
        heading_noise_deg: likewise for the start headings, degrees.

    **Version history.**

    * ``v0`` (``deform/<Scenario>-v0``, ``deform_env/<Scenario>-v0``): the initial release:
      pymunk unicycles, 72-ray lidar and 64-ray depth camera, A* guidance, team-shared reward,
      episode metrics with own / nominal / oracle formation errors.  Later internal changes
      (the episode bookkeeping in one place, the frame snapshot for the renderer) leave every
      observation, reward and metric value unchanged, bit for bit.  Package 0.3.0 adds two
      episode metrics, ``min_pair_distance`` and ``min_pair_distance_settled`` (centre to
      centre, m), and the ``random_maze`` / ``random_funnel`` families; every existing value is
      unchanged.  Package 0.5.0 runs a step as a few compiled calls (:mod:`deform_env.kernels`,
      :mod:`deform_env.chipmunk`; recorded whole episodes unchanged bit for bit: observations,
      rewards, infos and metrics) and opens the step's parts (:meth:`advance`,
      :attr:`kernel_arrays`, :attr:`pose`, :attr:`arc_lengths`, ``guidance_cache``) to
      :class:`deform_env.vector.VectorFormationEnv`.  After 0.5.0: faster ray culls and
      label-free assignments (the same values on the recorded episodes; see
      :func:`deform_env.formations.closest_label_free` for a near-tie within rounding);
      ``reset`` refuses options that are not a dict (a dict is ignored: it takes none), ``step``
      before ``reset`` says so, and the AEC view checks each action when it is given;
      ``threads`` (the same values); ``dynamics="kinematic"``; ``lazy_infos`` (the same
      values, built when first read); ``ray_directions="rotated"`` (ranges that differ by
      rounding); a pickled env's contacts: a copy taken while a robot touches an obstacle
      clears that contact when the robot leaves (its ``in_contact`` said True for ever before);
      the assignment step in one pass over the columns, a shape's solve stopped once it cannot
      be the closest, a metrics sample's geometry in one compiled call, and the oracle target's
      labelling by the warm-started solver where its optimum is the only one (SciPy's otherwise;
      the same values on the recorded episodes).
    """

    metadata = {
        "render_modes": ["human", "rgb_array"],
        "name": "deform_formation_v0",
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: Any = "corridor",
        num_robots: int | None = None,
        max_cycles: int | None = None,
        render_mode: str | None = None,
        robot: RobotConfig = RobotConfig(),
        physics: PhysicsConfig = PhysicsConfig(),
        lidar: LidarConfig = LidarConfig(),
        depth: DepthCameraConfig = DepthCameraConfig(),
        guidance: GuidanceConfig = GuidanceConfig(),
        rewards: RewardConfig = RewardConfig(),
        goal_radius: float | None = None,
        terminate_on_collision: bool = False,
        scenario_kwargs: dict | None = None,
        library: FormationLibrary | None = None,
        draw_rays: bool = False,
        start_noise: float = 0.05,
        heading_noise_deg: float = 2.0,
        camera: str = "world",
        render_size: tuple[int, int] = (1280, 720),
        trail_s: float = 5.0,
        threads: int = 1,
        dynamics: str = "pymunk",
        lazy_infos: bool = False,
        ray_directions: str = "exact",
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.source = ScenarioSource.resolve(scenario, **(scenario_kwargs or {}))
        default_n = self.source.fixed.team.num_robots if self.source.fixed is not None else 4
        n = int(num_robots if num_robots is not None else default_n)
        if n < 2:
            raise ValueError(f"num_robots must be at least 2, got {num_robots}")
        if max_cycles is not None and int(max_cycles) < 1:
            raise ValueError(f"max_cycles must be a positive integer, got {max_cycles}")
        self.num_robots = n
        self._max_cycles_arg = None if max_cycles is None else int(max_cycles)
        self.render_mode = render_mode
        self.robot, self.physics_config, self.guidance_config = robot, physics, guidance
        self.reward_config = rewards
        self.terminate_on_collision = bool(terminate_on_collision)
        self.draw_rays = draw_rays
        if camera not in ("world", "follow"):
            raise ValueError(f"camera must be 'world' or 'follow', got {camera!r}")
        if len(render_size) != 2 or min(int(render_size[0]), int(render_size[1])) < 64:
            raise ValueError(f"render_size must be (width, height) of at least 64 x 64 pixels, got {render_size!r}")
        self.camera, self.render_size, self.trail_s = camera, (int(render_size[0]), int(render_size[1])), float(trail_s)
        if threads is None:
            raise ValueError("threads must be an int between 1 and the number of numba threads, got None")
        self.threads = kernels.check_threads(threads)
        if dynamics not in DYNAMICS:
            raise ValueError(f"dynamics must be one of {DYNAMICS}, got {dynamics!r}")
        self.dynamics = dynamics
        if not isinstance(lazy_infos, (bool, np.bool_)):
            raise ValueError(f"lazy_infos must be True or False, got {lazy_infos!r}")
        self.lazy_infos = bool(lazy_infos)
        if start_noise < 0 or heading_noise_deg < 0:
            raise ValueError(f"start_noise and heading_noise_deg must be >= 0, got {start_noise}, {heading_noise_deg}")
        self.start_noise, self.heading_noise = float(start_noise), np.radians(heading_noise_deg)
        self.library = library if library is not None else FormationLibrary.generated(n)
        if self.library.num_robots != n:
            raise ValueError(f"library has {self.library.num_robots} slots per formation, the team has {n} robots")
        self.goal_radius = float(goal_radius) if goal_radius is not None else self.library.widest.circumradius() + 0.3
        self.lidar, self.depth = Lidar(lidar), DepthCamera(depth)
        self.sensors = SensorSuite(self.lidar if lidar.enabled else None, self.depth if depth.enabled else None, ray_directions)
        self.layout = ObservationLayout(
            n,
            lidar.num_rays if lidar.enabled else 0,
            depth.num_rays if depth.enabled else 0,
            (lidar.range_min, lidar.range_max),
            (depth.range_min, depth.range_max),
        )
        self.possible_agents = [f"robot_{i}" for i in range(n)]
        self.agents: list[str] = []
        # spaces: one Box per robot for its observation vector and its normalised (speed, turn)
        self._obs_space = self.layout.space()
        self._obs_lo, self._obs_hi = self.layout.bounds()
        self._no_rays = np.zeros((n, 0))
        self._reward_w = rewards.weights()
        self._act_space = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_spaces = {a: self._obs_space for a in self.possible_agents}
        self.action_spaces = {a: self._act_space for a in self.possible_agents}
        # the global state: x, y, heading, v, w per robot, then the goal and the elapsed fraction
        lim = np.tile(np.array([POSITION_LIMIT, POSITION_LIMIT, np.pi, SPEED_LIMIT, TURN_LIMIT], np.float32), n)
        self.state_space = gymnasium.spaces.Box(
            np.concatenate([-lim, [-POSITION_LIMIT, -POSITION_LIMIT, 0.0]]).astype(np.float32),
            np.concatenate([lim, [POSITION_LIMIT, POSITION_LIMIT, 1.0]]).astype(np.float32),
            dtype=np.float32,
        )
        self._np_random: np.random.Generator | None = None
        #: planned guidance of fixed scenarios, ``(name, start, goal) -> (grid, path)``; envs of
        #: the same robot and guidance settings may share one dict (the vector env's worlds do)
        self.guidance_cache: dict = {}
        self._intended: np.ndarray | None = None
        self._intended_name: str | None = None
        self._modes: tuple[str, ...] | None = None
        self._scans: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
        self._renderer = None
        self._kernel_arrays: KernelArrays | None = None
        self.team_spec: TeamSpec | None = None
        self.scenario: Scenario | None = None

    # ---------------------------------------------------------------------------- spaces
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.action_spaces[agent]

    @property
    def max_cycles(self) -> int:
        if self._max_cycles_arg is not None:
            return self._max_cycles_arg
        return self.scenario.max_cycles if self.scenario is not None else 2000

    @max_cycles.setter
    def max_cycles(self, value: int | None) -> None:
        if value is not None and int(value) < 1:
            raise ValueError(f"max_cycles must be a positive integer, got {value}")
        self._max_cycles_arg = None if value is None else int(value)

    @property
    def is_seeded(self) -> bool:
        """Whether the env has a random generator yet (a first ``reset`` without a seed makes one)."""
        return self._np_random is not None

    @property
    def trajectory(self) -> list[np.ndarray]:
        """Poses ``(N, 3)`` (x, y, heading) of every step of the current episode, the start included."""
        return self.log.trajectory

    @property
    def renderer(self):
        """The :class:`~deform_env.rendering.Renderer` of the frames rendered so far (None before
        the first ``render()``), e.g. for ``renderer.project(points)``."""
        return self._renderer

    @property
    def observed_formations(self) -> list[str]:
        """The library shapes the team was seen holding for 2 s, in order."""
        return self.log.shapes.sequence

    # ---------------------------------------------------------------------------- reset
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"reset: options must be a dict or None, got {type(options).__name__}")
        # a dict of options is accepted and ignored (the PettingZoo and Gymnasium convention, which
        # their API checks test): the scenario, the team and the rest are constructor arguments
        if seed is not None or self._np_random is None:
            self._np_random, _ = seeding.np_random(seed)
        rng = self._np_random
        self.scenario = sc = self.source.draw(rng, self.num_robots)
        self.obstacles = ObstacleSet.from_obstacles(list(sc.obstacles), np.asarray(sc.bounds))
        positions, self.start_formation = place_team(sc, self.obstacles, self.library, self.robot.radius)
        headings = np.full(self.num_robots, np.radians(sc.team.heading_deg))
        nominal_centroid = positions.mean(axis=0)
        positions, headings = self._perturb(positions, headings, rng)
        world_cls = KinematicWorld if self.dynamics == "kinematic" else World
        self.world = world_cls(list(sc.obstacles), np.asarray(sc.bounds), positions, headings, self.robot, self.physics_config)
        self.goal = np.asarray(sc.goal, float)
        self.path = self._guidance_path(sc, nominal_centroid)
        self._s = self.path.project(positions, None, 0.0, 0.0)
        self.log = EpisodeLog(self.library, self.start_formation, self.goal_radius, self.robot.radius, self.physics_config.dt,
                              self.obstacles, self.path, positions, headings)
        self.agents = list(self.possible_agents)
        self.steps = 0
        self._velocities = np.zeros((self.num_robots, 2))
        self._intended, self._intended_name, self._modes = None, None, None
        self.team_spec = TeamSpec(
            agents=tuple(self.possible_agents),
            radius=self.robot.radius,
            v_max=self.robot.v_max,
            w_max=self.robot.w_max,
            dt=self.physics_config.dt,
            lidar=self.lidar.config,
            lidar_offsets=self.lidar.offsets.copy(),
            depth=self.depth.config,
            depth_offsets=self.depth.offsets.copy(),
            layout=self.layout,
            library=self.library,
            start_formation=self.start_formation,
            goal_radius=self.goal_radius,
            lookahead=self.guidance_config.lookahead,
            scenario=sc.name,
        )
        self._pose = (positions.copy(), headings.copy())
        self._kernel_arrays = KernelArrays(
            self.path.table, self.path.s, self.obstacles.segments, self.obstacles.discs, self.obstacles.capsules, self.obstacles.boxes,
            self.obstacles.bounds, self.goal,
        )
        lidar, depth = self.sensors.scan(self.obstacles, positions, headings, self.robot.radius, self._np_random)
        look = self.path.point_at(self._s + self.guidance_config.lookahead)
        obs_arr, clipped, facts = self._observe(positions, headings, look, lidar, depth)
        obs = dict(zip(self.agents, obs_arr))
        zeros = np.zeros(self.num_robots, np.int64)
        infos = self._infos(facts, clipped, zeros, zeros, zeros, None, None)
        if self.render_mode == "human":
            self.render()
        return obs, infos

    def _perturb(self, positions: np.ndarray, headings: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Seeded start perturbation; a robot whose perturbed start would touch something keeps its own."""
        n = self.num_robots
        dp = rng.uniform(-self.start_noise, self.start_noise, (n, 2))
        dh = rng.uniform(-self.heading_noise, self.heading_noise, n)
        new = positions + dp
        ok = self.obstacles.signed_distance(new) >= self.robot.radius + 0.02
        d = np.linalg.norm(new[:, None] - new[None], axis=-1) + np.eye(n) * 1e9
        ok &= d.min(axis=1) >= 2 * self.robot.radius + 0.05
        return np.where(ok[:, None], new, positions), headings + dh

    def _guidance_path(self, sc: Scenario, start: np.ndarray) -> GuidancePath:
        key = (sc.name, tuple(np.round(start, 6)), tuple(self.goal)) if self.source.fixed is not None else None
        if key is not None and key in self.guidance_cache:
            self.grid = self.guidance_cache[key][0]
            return self.guidance_cache[key][1]
        g = self.guidance_config
        self.grid = OccupancyGrid.build(self.obstacles, self.robot.radius + g.margin, g.resolution)
        try:
            path = plan_path(self.grid, start, self.goal, g)
        except ValueError as e:
            raise ScenarioError(f"goal: no guidance path for scenario {sc.name!r}: {e}") from None
        if key is not None:
            self.guidance_cache[key] = (self.grid, path)
        return path

    # ---------------------------------------------------------------------------- step
    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            if self.scenario is None:
                raise RuntimeError("step() before reset(): call reset() first")
            raise RuntimeError("step() called on a finished episode; call reset() first")
        v, w, clipped_now = commands(actions, self.agents, self.possible_agents, self.robot.v_max, self.robot.w_max)
        p0, h0 = self._pose
        events = self.world.step(v, w)
        p1, h1 = self.world.pose()
        g, sensors, k = self.guidance_config, self.sensors, self.kernel_arrays
        args = (p0, h0, p1, h1, self.physics_config.dt, self._s, k.path_table, k.path_s, g.window_back, g.window_ahead, g.lookahead,
                sensors.offsets, sensors.rotation, k.segments, k.discs, self.robot.radius, sensors.range_max, sensors.n_lidar, sensors.limits, sensors.no_return)
        closest = None
        if self.threads > 1:  # the rays and the closest shape side by side (the same values)
            shapes = self.log.shapes
            cand, first, duals, cols = shapes.search(self.steps + 1, self.num_robots)
            with kernels.numba_threads(self.threads):
                lead = kernels.closest_lead(self.num_robots, len(cand), self.threads)
                *sensed, j, err = kernels.sense_closest(*args, self.library.slot_array, self.library.sorted_slots, cand, first, duals, cols,
                                                        self.threads, lead)
            closest = (j, err, cand)
        else:
            sensed = kernels.sense(*args)
        res = self.advance(v, w, clipped_now, events, (p1, h1), sensed, closest=closest)
        agents = list(self.agents)
        obs = dict(zip(agents, res.obs))
        rewards = dict(zip(agents, res.rewards.tolist()))
        terms_d = dict.fromkeys(agents, res.terminated)
        truncs_d = dict.fromkeys(agents, res.truncated)
        infos = self._infos(res.facts, res.obs_clipped, clipped_now, events[0], events[1], res.terms, res.episode)
        if res.terminated or res.truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terms_d, truncs_d, infos

    # ---------------------------------------------------------------------------- the step's parts
    @property
    def kernel_arrays(self) -> KernelArrays:
        """The current world's static arrays as the compiled kernels take them (set by ``reset``)."""
        if self._kernel_arrays is None:
            raise RuntimeError("kernel_arrays before reset()")
        return self._kernel_arrays

    @property
    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """``(positions (N, 2) m, headings (N,) rad)`` after the last step (or the reset)."""
        return self._pose

    @property
    def arc_lengths(self) -> np.ndarray:
        """``(N,)`` each robot's arc length on the guidance path, m (the projection's window centre)."""
        return self._s

    def advance(
        self,
        v: np.ndarray,
        w: np.ndarray,
        clipped: np.ndarray,
        events: tuple[np.ndarray, np.ndarray],
        pose: tuple[np.ndarray, np.ndarray],
        sensed: tuple,
        observed: tuple | None = None,
        closest: tuple | None = None,
    ) -> StepResult:
        """Everything of a step after the physics and the sensing kernel; ``step`` and
        :class:`deform_env.vector.VectorFormationEnv` (once per world) both end a step with it.

        Args:
            v, w: ``(N,)`` the commands the world was driven with (m/s, rad/s); clipped: ``(N,)``
                out-of-range action components.
            events: ``(obstacle, robot)`` collision events ``(N,)`` of the period.
            pose: ``(positions (N, 2), headings (N,))`` after it.
            sensed: :func:`deform_env.kernels.sense`'s result for this world.
            observed: :func:`deform_env.kernels.observe`'s result with the errors of *every*
                library shape, if computed already (a batch does); None computes it.
            closest: ``(j, error, candidates)`` the closest library shape of this step, if
                searched already (:func:`deform_env.kernels.sense_closest`); None searches.
        """
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        ev_o, ev_r = events
        p0 = self._pose[0]
        p1, h1 = pose
        self.steps += 1
        self._pose = (p1, h1)
        s_old = self._s
        self._velocities, self._s, look, ranges = sensed
        sensors = self.sensors
        lidar, depth = sensors.split(ranges) if len(sensors.offsets) else (None, None)
        if sensors.noisy:
            if observed is not None:
                raise ValueError("advance: precomputed observations cannot take sensor noise")
            lidar, depth = sensors.add_noise(lidar, depth, self._np_random)
        obs_arr, obs_clipped, facts = self._observe(p1, h1, look, lidar, depth, observed, closest)
        log = self.log
        log.record(v, w, p1, h1, p1 - p0, (ev_o, ev_r), clipped, facts, self._intended)
        ev, reached, collided = kernels.outcome(facts["goal_dist"], self.goal_radius, ev_o, ev_r)  # events are counts
        rew, terms = kernels.rewards(self._reward_w, self._s - s_old, facts["formation_error"], ev, reached, self.reward_config.per_robot)
        log.returns += rew
        terminated = reached or (self.terminate_on_collision and collided)
        truncated = (not terminated) and self.steps >= self.max_cycles
        episode = log.summary(self.scenario.name, reached, truncated) if terminated or truncated else None
        return StepResult(obs_arr, obs_clipped, rew, terms, terminated, truncated, facts, episode)

    # ---------------------------------------------------------------------------- helpers
    def _observe(self, p: np.ndarray, h: np.ndarray, look: np.ndarray, lidar: np.ndarray | None, depth: np.ndarray | None,
                 observed: tuple | None = None, closest: tuple | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
        """Observations ``(N, size) float32``, clipped counts ``(N,)`` and the step's facts at
        poses ``p (N, 2)``, ``h (N,)`` with look-ahead points ``(N, 2)`` and the readings
        (``observed``: see :meth:`advance`)."""
        self._scans = (lidar, depth)
        self.lookahead_points = look
        shapes = self.log.shapes
        if observed is None:
            # the readings as they come (views of the kernel's float64 ranges, or noisy copies)
            lid = lidar if lidar is not None and self.layout.lidar_rays else self._no_rays
            dep = depth if depth is not None and self.layout.depth_rays else self._no_rays
            k = self.kernel_arrays
            obs_arr, clipped, clear, clear_r, goal_dist, heading, _ = kernels.observe(
                p, h, self._velocities, look, k.goal, lid, dep, self._obs_lo, self._obs_hi, k.capsules, k.boxes, k.bounds,
                self.robot.radius, self.library.slot_array, _NO_CANDIDATES,
            )
            # the closest shape without the assignments that cannot win (the same choice and error as the argmin of all)
            if closest is None:
                name, err = shapes.observe(p, heading, self.steps)
            else:
                name, err = shapes.take_closest(int(closest[0]), float(closest[1]), closest[2])
        else:
            obs_arr, clipped, clear, clear_r, goal_dist, _, errors = observed
            cand = shapes.candidates(self.steps)
            name, err = shapes.take(errors[cand], cand)
        self.log.clearances(clear, clear_r)
        obst, mate = self.world.in_contact()
        facts = {
            "contact": obst | mate,
            "clearance": clear,
            "robot_clearance": clear_r,
            "goal_dist": goal_dist,
            "formation_error": err,
            "formation": name,
        }
        return obs_arr, clipped, facts

    def _infos(self, facts: dict, obs_clipped: np.ndarray, act_clipped: np.ndarray, ev_o: np.ndarray, ev_r: np.ndarray,
               terms: np.ndarray | None, episode: dict | None) -> dict[str, dict]:
        """``infos`` of every live agent (see the class docstring and :mod:`deform_env.infos`),
        with ``lazy_infos`` built when first read; ``terms`` ``(5, N)`` or None (all zero, at
        reset), ``episode`` the summary on the last step or None."""
        log, lazy = self.log, self.lazy_infos
        # build_infos' arguments; only a record read later needs its own copies of the agents
        # and of the counters the next step adds to
        record = (
            tuple(self.agents) if lazy else self.agents,
            facts["contact"], facts["clearance"], facts["robot_clearance"], facts["goal_dist"], self.goal_radius,
            log.events_obstacle + log.events_robot, facts["formation"], facts["formation_error"], ev_o, ev_r,
            act_clipped, log.action_clipped.copy() if lazy else log.action_clipped, obs_clipped,
            terms, not self.reward_config.per_robot, episode,
            None if episode is None else (log.returns.copy() if lazy else log.returns), int(self.steps),
        )
        return LazyInfos(record) if lazy else build_infos(*record)

    # ---------------------------------------------------------------------------- extras
    def state(self) -> np.ndarray:
        if self.scenario is None:
            raise RuntimeError("state() before reset()")
        p, h = self._pose
        per = np.column_stack([p, h, self._velocities]).ravel()
        s = np.concatenate([per, self.goal, [min(1.0, self.steps / self.max_cycles)]]).astype(np.float32)
        return np.clip(s, self.state_space.low, self.state_space.high)

    def set_intended_formation(self, points: np.ndarray | None, name: str | None = None, modes: list[str] | None = None) -> None:
        """Positions ``(N, 2)`` of a policy's formation target, robot order (None clears).

        The episode metrics measure the formation errors against it (the ``*_own`` entries of
        ``infos[agent]["episode"]``), and ``render()`` draws it, with the formation ``name`` and
        the robots' ``modes`` (``"formation"``, ``"avoidance"``, ``"recovery"``) in the heads-up
        line.  :func:`deform_env.rollout.rollout` calls it every step from the policy's
        ``intended_formation()``.
        """
        self._intended = None if points is None else np.asarray(points, float).reshape(-1, 2)
        self._intended_name = name
        self._modes = None if modes is None else tuple(str(m) for m in modes)

    #: the former name of :meth:`set_intended_formation`
    set_display_formation = set_intended_formation

    def snapshot(self, history: int | None = None):
        """What a frame shows, as a :class:`~deform_env.frame.FrameSnapshot` (copies); its
        trajectory holds every step so far, or the last ``history`` poses."""
        from .frame import FrameSnapshot

        if self.scenario is None:
            raise RuntimeError("snapshot() before reset()")
        lidar, depth = self._scans
        p = self.world.positions
        d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.diag(np.full(len(p), np.inf))
        return FrameSnapshot(
            scenario=self.scenario,
            path=self.path.points,
            goal=self.goal.copy(),
            goal_radius=self.goal_radius,
            radius=self.robot.radius,
            positions=self.world.positions,
            headings=self.world.headings,
            lookahead=np.asarray(self.lookahead_points, float).copy(),
            intended=None if self._intended is None else self._intended.copy(),
            lidar=None if lidar is None or not self.draw_rays else (lidar.copy(), self.lidar.offsets.copy()),
            depth=None if depth is None or not self.draw_rays else (depth.copy(), self.depth.offsets.copy()),
            trajectory=np.asarray(self.log.trajectory if history is None else self.log.trajectory[-max(1, history):]),
            dt=self.physics_config.dt,
            steps=self.steps,
            formation=self._intended_name or self.log.shapes.sequence[-1],
            modes=self._modes,
            collisions=int(self.log.events_obstacle.sum() + self.log.events_robot.sum() // 2),
            min_pair_distance=float(d.min()),
        )

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self.scenario is None:
            raise RuntimeError("render() before reset()")
        from .rendering import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.render_mode, self.metadata["render_fps"], self.render_size, self.camera, trail_s=self.trail_s)
        trail = int(round(self.trail_s / self.physics_config.dt)) + 2  # a frame draws only the trail
        return self._renderer.render(self.snapshot(history=trail))

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
