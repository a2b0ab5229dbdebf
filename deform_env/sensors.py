"""Range sensors: a 360-degree lidar and a forward depth camera, as fans of 2-D rays.

=================  ==========================================  ==========================================
                   ``Lidar`` (TurtleBot3 LDS)                  ``DepthCamera`` (RealSense D435, 2-D)
=================  ==========================================  ==========================================
rays               72, evenly over 360 deg, ray 0 straight     64, evenly over the 85.2 deg horizontal
                   ahead, counter-clockwise                    FOV, from the right edge to the left edge
range              0.12 - 3.5 m                                0.2 - 4.5 m
sees               obstacles, bounds fence and teammates       obstacles and the bounds fence; teammates
                                                               are *erased* as in the authors' code: a ray
                                                               whose first hit is a teammate reports no
                                                               return (``teammates="no_return"``) or looks
                                                               through it (``"transparent"``)
=================  ==========================================  ==========================================

Readings are distances from the robot centre along the ray.  No return gives ``range_max``; a hit
closer than ``range_min`` reads ``range_min``.  Optional Gaussian noise (``noise_std`` metres) is
drawn from the env's seeded generator and the result is clipped to ``[range_min, range_max]``.

All robots' rays are cast in one numba call (:func:`deform_env.geometry.cast_rays`), exact
against the analytic shapes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from .geometry import ObstacleSet, _cast_shared_into, cast_work

__all__ = ["LidarConfig", "DepthCameraConfig", "Lidar", "DepthCamera", "SensorSuite", "RAY_DIRECTIONS"]

#: How a ray's direction is computed, the ``ray_directions`` argument of the env.
#:
#: * ``"exact"`` (the default): ``(cos, sin)`` of the rounded angle ``heading + offset``, two
#:   C-library calls per ray, the readings of every recorded episode.
#: * ``"rotated"``: the heading's ``(cos, sin)``, computed once per robot, turned by each
#:   offset's (computed once per env): ``cos h cos a - sin h sin a`` and ``sin h cos a + cos h
#:   sin a``.  Each component differs from the exact one by rounding only (the sum ``h + a`` is
#:   itself rounded), and so does each range, most where a ray meets a wall at a grazing angle
#:   (``benchmarks/ray_directions_check.py`` measures it at random poses in fixed and generated
#:   worlds, the README gives its committed figures; ``tests/test_ray_directions.py`` holds
#:   1e-9 m).  It skips the 2 x 136 C-library calls per robot of the exact directions.
#:   Robots whose |heading| exceeds 1e3 rad keep the exact directions.
RAY_DIRECTIONS = ("exact", "rotated")


@dataclass(frozen=True)
class LidarConfig:
    """360-degree lidar.

    Attributes:
        num_rays: rays per scan.
        range_min: m.
        range_max: m.
        noise_std: Gaussian range noise, m (0 = exact).
        enabled: include the sensor (its observation block has zero length when off).
    """

    num_rays: int = 72
    range_min: float = 0.12
    range_max: float = 3.5
    noise_std: float = 0.0
    enabled: bool = True

    def angles(self) -> np.ndarray:
        """Ray offsets from the heading, rad, ``(num_rays,)``."""
        return np.arange(self.num_rays) * (2 * np.pi / max(self.num_rays, 1))


@dataclass(frozen=True)
class DepthCameraConfig:
    """Forward depth camera reduced to one horizontal row of rays.

    Attributes:
        num_rays: rays across the field of view.
        fov_deg: horizontal field of view, degrees.
        range_min: m.
        range_max: m.
        noise_std: Gaussian range noise, m.
        teammates: ``"no_return"`` or ``"transparent"`` (see module docstring).
        enabled: include the sensor.
    """

    num_rays: int = 64
    fov_deg: float = 85.2
    range_min: float = 0.2
    range_max: float = 4.5
    noise_std: float = 0.0
    teammates: str = "no_return"
    enabled: bool = True

    def __post_init__(self) -> None:
        if self.teammates not in ("no_return", "transparent"):
            raise ValueError(f"DepthCameraConfig.teammates must be 'no_return' or 'transparent', got {self.teammates!r}")

    def angles(self) -> np.ndarray:
        """Ray offsets from the heading, rad, right edge first, ``(num_rays,)``."""
        half = np.radians(self.fov_deg) / 2
        if self.num_rays == 1:
            return np.zeros(1)
        return np.linspace(-half, half, self.num_rays)


class Lidar:
    """Casts the lidar fan of every robot. See :class:`LidarConfig`."""

    def __init__(self, config: LidarConfig = LidarConfig()) -> None:
        self.config = config
        self.offsets = config.angles()

    def scan(
        self,
        world: ObstacleSet,
        positions: np.ndarray,
        headings: np.ndarray,
        radius: float,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        """Ranges ``(N, num_rays)`` in metres for robots at ``positions (N, 2)``, ``headings (N,)``."""
        return SensorSuite(self, None).scan(world, positions, headings, radius, rng)[0]


class DepthCamera:
    """Casts the depth-camera fan of every robot. See :class:`DepthCameraConfig`."""

    def __init__(self, config: DepthCameraConfig = DepthCameraConfig()) -> None:
        self.config = config
        self.offsets = config.angles()

    def scan(
        self,
        world: ObstacleSet,
        positions: np.ndarray,
        headings: np.ndarray,
        radius: float,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        """Ranges ``(N, num_rays)`` in metres; teammates handled per ``config.teammates``."""
        return SensorSuite(None, self).scan(world, positions, headings, radius, rng)[1]


class SensorSuite:
    """Both sensors of every robot in one compiled ray-casting call.

    Args:
        lidar: the lidar, or None.
        depth: the depth camera, or None.
        directions: how each ray's direction is computed, one of :data:`RAY_DIRECTIONS`.
    """

    def __init__(self, lidar: Lidar | None, depth: DepthCamera | None, directions: str = "exact") -> None:
        if directions not in RAY_DIRECTIONS:
            raise ValueError(f"ray_directions must be one of {RAY_DIRECTIONS}, got {directions!r}")
        self.lidar, self.depth = lidar, depth
        self.directions = directions
        fans = [x for x in (lidar, depth) if x is not None]
        self.offsets = np.concatenate([x.offsets for x in fans]) if fans else np.zeros(0)
        rot = np.stack([np.cos(self.offsets), np.sin(self.offsets)], axis=1) if directions == "rotated" else np.zeros((0, 2))
        self._rotation = np.ascontiguousarray(rot, dtype=np.float64)
        self._rotation.flags.writeable = False
        self.n_lidar = len(lidar.offsets) if lidar is not None else 0
        self.range_max = max((x.config.range_max for x in fans), default=0.0)
        lc = lidar.config if lidar is not None else LidarConfig()
        dc = depth.config if depth is not None else DepthCameraConfig()
        self._limits = (lc.range_min, lc.range_max, dc.range_min, dc.range_max)
        self._limits_array = np.array(self._limits, np.float64)
        self._limits_array.flags.writeable = False
        self._no_return = dc.teammates == "no_return"
        self._noisy = any(x.config.noise_std > 0 for x in fans)

    def scan(
        self,
        world: ObstacleSet,
        positions: np.ndarray,
        headings: np.ndarray,
        radius: float,
        rng: np.random.Generator | None = None,
    ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """``(lidar ranges (N, L) or None, depth ranges (N, D) or None)``, metres."""
        if len(self.offsets) == 0:
            return None, None
        p = np.ascontiguousarray(positions, dtype=np.float64)
        h = np.ascontiguousarray(headings, dtype=np.float64)
        r = _scan(p, h, self.offsets, self.rotation, world.segments, world.discs, float(radius), self.range_max, self.n_lidar, *self._limits, self._no_return)
        lid, dep = self.split(r)
        return self.add_noise(lid, dep, rng) if rng is not None else (lid, dep)

    @property
    def rotation(self) -> np.ndarray:
        """``(L + D, 2)`` each ray offset's cosine and sine with ``directions="rotated"``, else
        ``(0, 2)`` (the scan kernel's ``rot``; read-only)."""
        return self._rotation

    @property
    def limits(self) -> np.ndarray:
        """``(4,)`` lidar range_min, range_max, depth range_min, range_max, m (the scan kernel's; read-only)."""
        return self._limits_array

    @property
    def no_return(self) -> bool:
        """Whether a depth ray whose first hit is a teammate reports no return."""
        return self._no_return

    @property
    def noisy(self) -> bool:
        """Whether either sensor adds range noise (their configs are frozen: fixed at construction)."""
        return self._noisy

    def split(self, ranges: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The kernel's ranges ``(N, L + D)`` as ``(lidar (N, L) or None, depth (N, D) or None)`` (views)."""
        lid = ranges[:, : self.n_lidar] if self.lidar is not None else None
        dep = ranges[:, self.n_lidar :] if self.depth is not None else None
        return lid, dep

    def add_noise(self, lid: np.ndarray | None, dep: np.ndarray | None, rng: np.random.Generator) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The readings with each sensor's Gaussian noise (lidar drawn first), clipped to its range."""
        if lid is not None and self.lidar.config.noise_std > 0:
            c = self.lidar.config
            lid = np.clip(lid + rng.normal(0.0, c.noise_std, lid.shape), c.range_min, c.range_max)
        if dep is not None and self.depth.config.noise_std > 0:
            c = self.depth.config
            dep = np.clip(dep + rng.normal(0.0, c.noise_std, dep.shape), c.range_min, c.range_max)
        return lid, dep


@nb.njit(cache=True)
def scan_work(n, n_rays, n_segs, n_discs):  # pragma: no cover - compiled
    """The work arrays of :func:`_scan_rows_into` for n robots of ``n_rays`` rays among up to
    ``n_segs`` segments and ``n_discs`` obstacle discs: the ray angles ``(n, n_rays)``, the
    teammate discs ``(n, 3)``, the robots' indices ``(n,)`` and the ray cast's
    (:func:`deform_env.geometry.cast_work`)."""
    obst, mate, fb, ib, have = cast_work(n, n_rays, n_segs, n_discs + n)
    return np.empty((n, n_rays)), np.empty((n, 3)), np.empty(n, np.int64), obst, mate, fb, ib, have


@nb.njit(cache=True)
def _scan_rows(p, h, offsets, rot, segs, discs, radius, rmax, n_lidar, l_lo, l_hi, d_lo, d_hi, no_return, lo_row, hi_row, out):  # pragma: no cover
    """The readings of robots ``lo_row .. hi_row - 1`` into those rows of ``out`` ``(N, L + D)``
    (every robot a teammate disc); each robot's readings as :func:`_scan` gives them."""
    work = scan_work(p.shape[0], offsets.shape[0], segs.shape[0], discs.shape[0])
    _scan_rows_into(p, h, offsets, rot, segs, discs, radius, rmax, n_lidar, l_lo, l_hi, d_lo, d_hi, no_return, lo_row, hi_row, out, work)


@nb.njit(cache=True, _nrt=False)
def _scan_rows_into(p, h, offsets, rot, segs, discs, radius, rmax, n_lidar, l_lo, l_hi, d_lo, d_hi, no_return, lo_row, hi_row, out,
                    work):  # pragma: no cover - compiled
    """:func:`_scan_rows` in the work arrays of :func:`scan_work` (sized for at least these
    robots, rays, segments and discs; a set serves one ``offsets``)."""
    n = p.shape[0]
    m = hi_row - lo_row
    angles_buf, robots, idx_buf, obst_buf, mate_buf, fb, ib, have = work
    angles = angles_buf[:m, : offsets.shape[0]]
    obst, mate = obst_buf[:m, : offsets.shape[0]], mate_buf[:m, : offsets.shape[0]]
    idx = idx_buf[:m]
    robots = robots[:n]
    for i in range(n):
        robots[i, 0], robots[i, 1], robots[i, 2] = p[i, 0], p[i, 1], radius
    for r in range(m):
        i = lo_row + r
        idx[r] = i
        for k in range(offsets.shape[0]):
            angles[r, k] = h[i] + offsets[k]
    _cast_shared_into(p[lo_row:hi_row], angles, segs, discs, robots, idx, rmax, h[lo_row:hi_row], offsets, rot, obst, mate, fb, ib, have)
    for r in range(m):
        for k in range(offsets.shape[0]):
            if k < n_lidar:
                d, lo, hi = min(obst[r, k], mate[r, k]), l_lo, l_hi
            else:
                d, lo, hi = obst[r, k], d_lo, d_hi
                if no_return and mate[r, k] < d:
                    d = np.inf
            out[lo_row + r, k] = min(max(d, lo), hi)


@nb.njit(cache=True)
def _scan(p, h, offsets, rot, segs, discs, radius, rmax, n_lidar, l_lo, l_hi, d_lo, d_hi, no_return):  # pragma: no cover
    out = np.empty((p.shape[0], offsets.shape[0]))
    _scan_rows(p, h, offsets, rot, segs, discs, radius, rmax, n_lidar, l_lo, l_hi, d_lo, d_hi, no_return, 0, p.shape[0], out)
    return out
