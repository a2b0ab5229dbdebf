"""The pymunk world: static obstacles, unicycle robots, contacts and collision events.

* Walls are pymunk segments with ``radius = thickness / 2`` (capsules), boxes are polygons,
  cylinders are circles, all on the space's static body.  The scenario bounds are a fence of
  segments whose inner faces lie on the bounds: robots cannot leave them.
* Each robot is a dynamic circle (TurtleBot3 Burger: radius 0.105 m, 1 kg) driven as a
  unicycle (Eq. 1) the way Chipmunk's top-down "tank" example drives bodies: a kinematic
  control body moves with the command — velocity ``v (cos th, sin th)`` along the robot's
  current heading ``th`` and angular velocity ``w``, refreshed every sub-step — and a pivot
  joint plus a gear joint (no positional bias, force and torque capped at ``drive_force``,
  ``drive_torque``) pull the robot's velocity onto it.  The contact solver sees those joints
  and the contacts together, so walls and teammates really stop a robot, a robot cannot shove
  a teammate harder than its wheels could, and the wheels' grip keeps it from sliding
  sideways.  Friction between shapes is zero so contacts do not spin the robots.
* With ``substeps`` sub-steps per 0.1 s control period a robot moves at most
  ``v_max * dt / substeps`` per sub-step (4.4 mm at the default 5); with a collision slop of
  1 mm and a stiff positional correction (``collision_bias``) the deepest penetration of a
  robot driven into a wall at full speed is about 2 mm, well under 1 cm (tested).
* A *collision event* is counted when pymunk's ``begin`` handler fires for a robot–obstacle or
  robot–robot pair that had been apart for at least ``event_gap`` seconds, so a robot grinding
  along a wall counts once, not at every sub-step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk
from pymunk._chipmunk import lib as _cp  # direct Chipmunk calls on the hot path (pymunk 7.x)

from . import chipmunk
from .geometry import box_corners, wrap_angle

__all__ = ["RobotConfig", "PhysicsConfig", "World", "step_worlds"]

_ROBOT, _OBSTACLE = 1, 2


@dataclass(frozen=True)
class RobotConfig:
    """A TurtleBot3 Burger as a disc (Table I limits).

    Attributes:
        radius: collision radius, m.
        v_max: maximum forward speed, m/s (v in [0, v_max]).
        w_max: maximum turn rate, rad/s (w in [-w_max, w_max]).
        mass: kg.
        drive_force: the most force the wheels exert to follow the command, N.
        drive_torque: likewise for turning, N m.
    """

    radius: float = 0.105
    v_max: float = 0.22
    w_max: float = 1.5
    mass: float = 1.0
    drive_force: float = 20.0
    drive_torque: float = 2.0


@dataclass(frozen=True)
class PhysicsConfig:
    """Integration settings.

    Attributes:
        dt: control period (the paper's t_k), s.
        substeps: physics sub-steps per control period.
        collision_slop: allowed contact overlap before pymunk corrects it, m.
        collision_bias: fraction of an overlap left uncorrected after one second.
        event_gap: minimum time apart before a re-touch counts as a new collision event, s.
        fence: half-thickness of the bounds fence, m.
    """

    dt: float = 0.1
    substeps: int = 5
    collision_slop: float = 0.001
    collision_bias: float = 1e-6
    event_gap: float = 0.5
    fence: float = 0.05


class World:
    """One pymunk space holding the static map and N robots.

    Args:
        obstacles: scenario obstacles (``Wall``/``Box``/``Cylinder``).
        bounds: ``((xmin, ymin), (xmax, ymax))``.
        positions: ``(N, 2)`` start positions, m.
        headings: ``(N,)`` start headings, rad.
        robot: robot model.
        config: integration settings.
        compiled: drive the robots from compiled code (:mod:`deform_env.chipmunk`; the same C
            calls in the same order, so the same result) where the platform allows.
    """

    def __init__(
        self,
        obstacles: list,
        bounds: np.ndarray,
        positions: np.ndarray,
        headings: np.ndarray,
        robot: RobotConfig = RobotConfig(),
        config: PhysicsConfig = PhysicsConfig(),
        compiled: bool = True,
    ) -> None:
        self.robot = robot
        self.config = config
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.collision_slop = config.collision_slop
        self.space.collision_bias = config.collision_bias
        self.space.iterations = 20
        self._add_static(obstacles, np.asarray(bounds, float).reshape(2, 2))
        n = len(positions)
        self.num_robots = n
        self.bodies: list[pymunk.Body] = []
        self.controls: list[pymunk.Body] = []
        moment = pymunk.moment_for_circle(robot.mass, 0.0, robot.radius)
        for i in range(n):
            body = pymunk.Body(robot.mass, moment)
            body.position = (float(positions[i][0]), float(positions[i][1]))
            body.angle = float(headings[i])
            shape = pymunk.Circle(body, robot.radius)
            shape.friction = 0.0
            shape.elasticity = 0.0
            shape.collision_type = _ROBOT
            control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            control.position = body.position
            pivot = pymunk.PivotJoint(control, body, (0.0, 0.0), (0.0, 0.0))
            pivot.max_bias, pivot.max_force = 0.0, robot.drive_force
            gear = pymunk.GearJoint(control, body, 0.0, 1.0)
            gear.max_bias, gear.max_force = 0.0, robot.drive_torque
            self.space.add(body, shape, control, pivot, gear)
            self.bodies.append(body)
            self.controls.append(control)
        self._index_shapes()
        self._clock = np.zeros(1)  # simulated time, s (an array: the compiled drive loop advances it)
        self._last_apart: dict[tuple, float] = {}
        self._touching: set[tuple] = set()
        self._touch_count = np.zeros(1, np.int64)  # len(_touching), kept by the handlers (bind_touching)
        self.obstacle_events = np.zeros(n, np.int64)
        self.robot_events = np.zeros(n, np.int64)
        self.space.on_collision(_ROBOT, _OBSTACLE, begin=self._begin, separate=self._separate)
        self.space.on_collision(_ROBOT, _ROBOT, begin=self._begin, separate=self._separate)
        self._bind_handles()
        self._compiled = compiled and chipmunk.AVAILABLE
        self._fns = chipmunk.functions() if self._compiled else None
        if self._compiled:
            self.space.step(0.0)  # pymunk validates the new bodies; Chipmunk returns at once for dt = 0

    _HANDLES = ("_cspace", "_cbodies", "_ccontrols", "addresses")

    def _bind_handles(self) -> None:
        """The Chipmunk handles and addresses of the hot path (pymunk 7.x), from the pymunk objects."""
        self._cspace = self.space._space
        self._cbodies = [b._body for b in self.bodies]
        self._ccontrols = [c._body for c in self.controls]
        #: ``(cpSpace *, cpBody * of the robots (N,), of their control bodies (N,))`` as ints
        self.addresses = (
            chipmunk.address(self._cspace),
            np.array([chipmunk.address(b) for b in self._cbodies], np.int64),
            np.array([chipmunk.address(c) for c in self._ccontrols], np.int64),
        )

    def __getstate__(self) -> dict:
        """Picklable (pymunk pickles its objects): the C handles are left out and rebuilt."""
        return {k: v for k, v in self.__dict__.items() if k not in self._HANDLES}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind_handles()
        self._index_shapes()  # the shapes are new objects: their ids changed, the books' keys did not

    def _index_shapes(self) -> None:
        """``_shape_index``: each robot's shape to its robot; ``_static_index``: each static shape
        to its place in ``_static_shapes``.  The collision books key pairs by these indices, not
        by the objects' ids, so they hold across a pickle."""
        self._shape_index: dict[int, int] = {id(s): i for i, b in enumerate(self.bodies) for s in b.shapes}
        self._static_index: dict[int, int] = {id(s): k for k, s in enumerate(self._static_shapes)}

    @property
    def time(self) -> float:
        """Simulated time since the world was built, s."""
        return float(self._clock[0])

    @property
    def validated(self) -> bool:
        """Whether pymunk has validated the bodies (its own first step does); the compiled drive
        loop is used from then on."""
        return not self.space._bodies_to_check

    @property
    def drives_compiled(self) -> bool:
        """Whether :meth:`step` (and :func:`step_worlds`) takes the compiled drive loop now: the
        platform allows it and pymunk has validated the bodies.  Once True it stays True (no
        bodies are added later)."""
        return self._compiled and self.validated

    # -- construction -------------------------------------------------------------------------
    def _add_static(self, obstacles: list, bounds: np.ndarray) -> None:
        sb = self.space.static_body
        shapes: list[pymunk.Shape] = []
        for ob in obstacles:
            if ob.kind == "wall":
                shapes.append(pymunk.Segment(sb, tuple(ob.a), tuple(ob.b), 0.5 * ob.thickness))
            elif ob.kind == "box":
                c = box_corners(np.asarray(ob.center), (0.5 * ob.size[0], 0.5 * ob.size[1]), np.radians(ob.yaw_deg))
                shapes.append(pymunk.Poly(sb, [tuple(p) for p in c]))
            elif ob.kind == "cylinder":
                shapes.append(pymunk.Circle(sb, ob.radius, tuple(ob.center)))
        (x0, y0), (x1, y1) = bounds
        r = self.config.fence
        for a, b in (
            ((x0 - r, y0 - r), (x1 + r, y0 - r)),
            ((x1 + r, y0 - r), (x1 + r, y1 + r)),
            ((x1 + r, y1 + r), (x0 - r, y1 + r)),
            ((x0 - r, y1 + r), (x0 - r, y0 - r)),
        ):
            shapes.append(pymunk.Segment(sb, a, b, r))
        for s in shapes:
            s.friction = 0.0
            s.elasticity = 0.0
            s.collision_type = _OBSTACLE
        self.space.add(*shapes)
        self._static_shapes = shapes

    # -- collision bookkeeping ----------------------------------------------------------------
    def _key(self, arbiter: pymunk.Arbiter) -> tuple[tuple, list[int], bool]:
        a, b = arbiter.shapes
        ia, ib = self._shape_index.get(id(a)), self._shape_index.get(id(b))
        if ia is not None and ib is not None:
            return ("r", min(ia, ib), max(ia, ib)), [ia, ib], True
        robot = ia if ia is not None else ib
        other = b if ia is not None else a
        return ("o", robot, self._static_index[id(other)]), [robot], False

    def _begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        key, robots, rr = self._key(arbiter)
        self._touching.add(key)
        self._touch_count[0] = len(self._touching)
        if self.time - self._last_apart.get(key, -np.inf) >= self.config.event_gap:
            counter = self.robot_events if rr else self.obstacle_events
            for i in robots:
                counter[i] += 1
        self._last_apart[key] = np.inf  # touching: no "apart" time until it separates

    def _separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        key, _, _ = self._key(arbiter)
        self._touching.discard(key)
        self._touch_count[0] = len(self._touching)
        self._last_apart[key] = self.time

    # -- state --------------------------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        """``(N, 2)`` robot positions, m."""
        get = _cp.cpBodyGetPosition
        out = np.empty((self.num_robots, 2))
        for i, b in enumerate(self.bodies):
            q = get(b._body)
            out[i, 0], out[i, 1] = q.x, q.y
        return out

    @property
    def headings(self) -> np.ndarray:
        """``(N,)`` headings wrapped to [-pi, pi), rad."""
        get = _cp.cpBodyGetAngle
        a = np.array([get(b._body) for b in self.bodies], dtype=float)
        return wrap_angle(a)

    def in_contact(self) -> tuple[np.ndarray, np.ndarray]:
        """Per robot: touching an obstacle now, touching a teammate now."""
        obst = np.zeros(self.num_robots, bool)
        mate = np.zeros(self.num_robots, bool)
        for key in self._touching:
            if key[0] == "r":
                mate[key[1]] = mate[key[2]] = True
            else:
                obst[key[1]] = True
        return obst, mate

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """``(positions (N, 2) m, headings (N,) rad wrapped to [-pi, pi))`` in one pass."""
        if self._compiled:  # the same C calls and the same wrap, from compiled code
            return chipmunk.poses(self._fns, self.addresses[1])
        get_p, get_a = _cp.cpBodyGetPosition, _cp.cpBodyGetAngle
        xy, ang = [], []
        pi, tau = math.pi, 2 * math.pi
        for b in self._cbodies:
            q = get_p(b)
            xy.append((q.x, q.y))
            ang.append((get_a(b) + pi) % tau - pi)  # Python's float % is numpy's: wrap_angle exactly
        return np.array(xy), np.array(ang)

    def bind_clock(self, buffer: np.ndarray) -> None:
        """Keep the simulated time in ``buffer`` (a ``(1,)`` float64 view, e.g. one row of a
        batch's clocks that :func:`step_worlds` advances), starting from the current time."""
        buffer[0] = self._clock[0]
        self._clock = buffer

    def bind_touching(self, buffer: np.ndarray) -> None:
        """Keep the number of touching pairs (robot-obstacle and robot-robot) in ``buffer`` (a
        ``(1,)`` int64 view, e.g. one entry of a batch's array), so a batch finds the worlds with
        a contact without asking each (:attr:`touching` is ``buffer[0] > 0``)."""
        buffer[0] = len(self._touching)
        self._touch_count = buffer

    def unbind_touching(self) -> None:
        """Keep the touching count in a buffer of the world's own again (after
        :meth:`bind_touching`): a batch calls it before it drops the world, since pymunk calls the
        ``separate`` handler of every pair still touching when it frees the space, which the
        garbage collector may do much later, and the count must not land in the entry that the
        world's successor now holds."""
        self._touch_count = np.array([len(self._touching)], np.int64)

    def bind_events(self, obstacle: np.ndarray, robot: np.ndarray) -> None:
        """Count the collision events into ``obstacle`` and ``robot`` (``(N,)`` int64 views,
        e.g. rows of a batch's arrays that :func:`step_worlds` zeroes all at once)."""
        obstacle[:], robot[:] = self.obstacle_events, self.robot_events
        self.obstacle_events, self.robot_events = obstacle, robot

    @property
    def touching(self) -> bool:
        """Whether some robot touches something now (see :meth:`in_contact`)."""
        return bool(self._touching)

    def begin_period(self) -> None:
        """Zero the period's collision event counters (the collision handlers count into them)."""
        self.obstacle_events[:] = 0
        self.robot_events[:] = 0

    def step(self, v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Drive every robot with its unicycle command for one control period.

        Args:
            v: ``(N,)`` forward speeds, m/s.
            w: ``(N,)`` turn rates, rad/s.

        Returns:
            ``(obstacle_events, robot_events)``: ``(N,)`` new collision events this period.
        """
        self.begin_period()
        h = self.config.dt / self.config.substeps
        v = np.ascontiguousarray(v, dtype=np.float64)
        w = np.ascontiguousarray(w, dtype=np.float64)
        if self.drives_compiled:
            space, bodies, controls = self.addresses
            chipmunk.drive(self._fns, np.array([space], np.int64), bodies, controls, v, w, h, self.config.substeps, self._clock)
            return self.obstacle_events.copy(), self.robot_events.copy()
        get_angle, set_vel, set_avel = _cp.cpBodyGetAngle, _cp.cpBodySetVelocity, _cp.cpBodySetAngularVelocity
        drives = list(zip(self._cbodies, self._ccontrols, v.tolist(), w.tolist()))
        for _ in range(self.config.substeps):
            for body, control, vi, wi in drives:
                th = get_angle(body)
                set_vel(control, (vi * math.cos(th), vi * math.sin(th)))
                set_avel(control, wi)
            self.space.step(h)
            self._clock[0] += h
        return self.obstacle_events.copy(), self.robot_events.copy()


def step_worlds(worlds: list[World], v: np.ndarray, w: np.ndarray, addresses: tuple[np.ndarray, np.ndarray, np.ndarray],
                clocks: np.ndarray, events: tuple[np.ndarray, np.ndarray], parallel: bool = False, compiled: bool = False) -> None:
    """One control period of several worlds of N robots each, world by world, as each world's
    :meth:`World.step` would; one compiled call when every world allows it.

    Args:
        worlds: W worlds of the same N, config and robot model.
        v, w: ``(W * N,)`` commands, world by world (m/s, rad/s).
        addresses: ``(spaces (W,), bodies (W * N,), controls (W * N,))`` the worlds'
            :attr:`World.addresses` end to end.
        clocks: ``(W,)`` the array the worlds' clocks are bound to (:meth:`World.bind_clock`).
        events: ``(obstacle (W, N), robot (W, N))`` the arrays the worlds' event counters are
            bound to (:meth:`World.bind_events`); they hold the period's events afterwards.
        parallel: share the worlds among numba's threads (:func:`deform_env.chipmunk.drive_parallel`;
            each world ends as it would alone).
        compiled: the caller knows that every world :attr:`~World.drives_compiled` (a batch
            checks once per reset, not at every step); False: each world is asked.
    """
    n = worlds[0].num_robots
    v = np.ascontiguousarray(v, dtype=np.float64)
    w = np.ascontiguousarray(w, dtype=np.float64)
    if not (compiled or all(x.drives_compiled for x in worlds)):  # world by world, a Python loop each
        for k, x in enumerate(worlds):
            x.step(v[k * n : (k + 1) * n], w[k * n : (k + 1) * n])
        return
    events[0][:] = 0
    events[1][:] = 0
    cfg = worlds[0].config
    drive = chipmunk.drive_parallel if parallel and len(worlds) > 1 else chipmunk.drive
    drive(worlds[0]._fns, *addresses, v, w, cfg.dt / cfg.substeps, cfg.substeps, clocks)
