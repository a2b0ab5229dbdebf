"""Frames (pygame-ce) and figures (matplotlib).

:class:`Renderer` draws a :class:`FrameSnapshot` (``env.snapshot()``: copies of what a frame
shows, so the renderer never reads the env): obstacles, the bounds, the guidance path, the
goal and its arrival circle, the robots with their headings and look-ahead points, optionally
the sensor rays, and the formation target a policy reports (``env.set_intended_formation``).
``rgb_array`` returns ``uint8 (H, W, 3)``; ``human`` opens a window on the first call only.
Headless machines: set ``SDL_VIDEODRIVER=dummy``.

:func:`plot_episode` writes a trajectory picture of a finished episode with matplotlib
(formation outlines drawn at intervals, like the paper's Fig. 8/9a).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .geometry import box_corners
from .scenarios import Scenario

__all__ = ["FrameSnapshot", "Renderer", "plot_episode", "plot_scenario", "save_gif"]

_COLORS = [
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
]


@dataclass(frozen=True)
class FrameSnapshot:
    """What one frame (or an episode figure) shows, taken from the env by ``env.snapshot()``.

    Attributes:
        scenario: the world (obstacles, bounds, name).
        path: ``(P, 2)`` guidance path points, m.
        goal: ``(2,)`` the goal, m; goal_radius: the arrival radius, m.
        radius: robot radius, m.
        positions: ``(N, 2)`` m; headings: ``(N,)`` rad.
        lookahead: ``(N, 2)`` each robot's look-ahead point, m.
        intended: ``(N, 2)`` the policy's formation target in robot order, or None.
        lidar, depth: ``(ranges (N, R), ray offsets (R,))`` when rays are drawn, else None.
        trajectory: ``(T + 1, N, 3)`` x, y, heading of every step so far.
        dt: control period, s; steps: steps taken.
    """

    scenario: Scenario
    path: np.ndarray
    goal: np.ndarray
    goal_radius: float
    radius: float
    positions: np.ndarray
    headings: np.ndarray
    lookahead: np.ndarray
    intended: np.ndarray | None
    lidar: tuple[np.ndarray, np.ndarray] | None
    depth: tuple[np.ndarray, np.ndarray] | None
    trajectory: np.ndarray
    dt: float
    steps: int


def _snapshot(source: Any) -> FrameSnapshot:
    """A :class:`FrameSnapshot` itself, or the snapshot of an env."""
    return source if isinstance(source, FrameSnapshot) else source.snapshot()


class Renderer:
    """Draws :class:`FrameSnapshot` frames with pygame.

    Args:
        mode: ``"rgb_array"`` or ``"human"``.
        fps: frame rate of the human window.
        max_size: longest side of the frame, pixels.
    """

    def __init__(self, mode: str, fps: int = 10, max_size: int = 800) -> None:
        import pygame

        self.pygame = pygame
        self.mode, self.fps, self.max_size = mode, fps, max_size
        self.window = None
        self.clock = None
        self._key = None

    def _setup(self, bounds: np.ndarray) -> None:
        (x0, y0), (x1, y1) = bounds
        self.scale = self.max_size / max(x1 - x0, y1 - y0)
        self.size = (max(1, int(round((x1 - x0) * self.scale))), max(1, int(round((y1 - y0) * self.scale))))
        self.origin = np.array([x0, y1])
        self._key = tuple(np.asarray(bounds).ravel())

    def px(self, p: np.ndarray) -> np.ndarray:
        """World (m) to pixel coordinates (y down)."""
        p = np.asarray(p, float)
        return np.stack([(p[..., 0] - self.origin[0]) * self.scale, (self.origin[1] - p[..., 1]) * self.scale], -1)

    def render(self, frame: FrameSnapshot) -> np.ndarray | None:
        pg = self.pygame
        bounds = np.asarray(frame.scenario.bounds, float)
        if self._key != tuple(bounds.ravel()):
            self._setup(bounds)
            self.window = None if self.mode == "rgb_array" else self.window
        surf = pg.Surface(self.size)
        surf.fill((255, 255, 255))
        s = self.scale
        for ob in frame.scenario.obstacles:
            if ob.kind == "wall":
                a, b = self.px(ob.a), self.px(ob.b)
                wpx = max(1, int(round(ob.thickness * s)))
                pg.draw.line(surf, (60, 60, 60), a, b, wpx)
                for q in (a, b):
                    pg.draw.circle(surf, (60, 60, 60), q, max(1, wpx / 2))
            elif ob.kind == "box":
                c = box_corners(np.asarray(ob.center), (0.5 * ob.size[0], 0.5 * ob.size[1]), np.radians(ob.yaw_deg))
                pg.draw.polygon(surf, (60, 60, 60), [tuple(q) for q in self.px(c)])
            else:
                pg.draw.circle(surf, (60, 60, 60), self.px(ob.center), max(1, ob.radius * s))
        pg.draw.rect(surf, (0, 0, 0), pg.Rect(0, 0, *self.size), 2)
        path = self.px(frame.path)
        if len(path) >= 2:
            pg.draw.lines(surf, (120, 170, 255), False, [tuple(q) for q in path], 2)
        g = self.px(frame.goal)
        pg.draw.circle(surf, (40, 170, 60), g, max(2, frame.goal_radius * s), 2)
        pg.draw.circle(surf, (40, 170, 60), g, 4)
        p, h = frame.positions, frame.headings
        for rays, col in ((frame.lidar, (255, 200, 200)), (frame.depth, (200, 200, 255))):
            if rays is not None:
                ranges, offsets = rays
                ang = h[:, None] + offsets[None]
                ends = p[:, None, :] + ranges[..., None] * np.stack([np.cos(ang), np.sin(ang)], -1)
                for i in range(len(p)):
                    for e in self.px(ends[i]):
                        pg.draw.line(surf, col, self.px(p[i]), e, 1)
        if frame.intended is not None:
            for q in self.px(frame.intended):
                r = max(3, int(frame.radius * s))
                pg.draw.rect(surf, (200, 0, 0), pg.Rect(q[0] - r, q[1] - r, 2 * r, 2 * r), 1)
        for i in range(len(p)):
            col = _COLORS[i % len(_COLORS)]
            c = self.px(p[i])
            r = max(3, frame.radius * s)
            pg.draw.circle(surf, col, c, r)
            tip = self.px(p[i] + 1.6 * frame.radius * np.array([np.cos(h[i]), np.sin(h[i])]))
            pg.draw.line(surf, (0, 0, 0), c, tip, 2)
            pg.draw.circle(surf, col, self.px(frame.lookahead[i]), 2)
        if self.mode == "human":
            if self.window is None:
                pg.init()
                pg.display.init()
                self.window = pg.display.set_mode(self.size)
                pg.display.set_caption(f"deform-env: {frame.scenario.name}")
                self.clock = pg.time.Clock()
            self.window.blit(surf, (0, 0))
            pg.event.pump()
            pg.display.flip()
            self.clock.tick(self.fps)
            return None
        return np.ascontiguousarray(np.transpose(pg.surfarray.pixels3d(surf), (1, 0, 2)), dtype=np.uint8)

    def close(self) -> None:
        if self.window is not None:
            self.pygame.display.quit()
            self.window = None


def _draw_obstacles(ax, scenario) -> None:
    from matplotlib.patches import Circle, Polygon

    for ob in scenario.obstacles:
        if ob.kind == "wall":
            ax.plot([ob.a[0], ob.b[0]], [ob.a[1], ob.b[1]], color="0.25", lw=2.5, solid_capstyle="round")
        elif ob.kind == "box":
            c = box_corners(np.asarray(ob.center), (0.5 * ob.size[0], 0.5 * ob.size[1]), np.radians(ob.yaw_deg))
            ax.add_patch(Polygon(c, closed=True, color="0.35"))
        else:
            ax.add_patch(Circle(ob.center, ob.radius, color="0.35"))
    (x0, y0), (x1, y1) = scenario.bounds
    ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color="k", lw=1)


def plot_scenario(scenario, out: str | Path, start: np.ndarray | None = None, path: np.ndarray | None = None) -> Path:
    """A picture of a scenario: obstacles, start positions, guidance path and goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (x0, y0), (x1, y1) = scenario.bounds
    fig, ax = plt.subplots(figsize=(6.0, 6.0 * (y1 - y0) / (x1 - x0) + 0.6))
    _draw_obstacles(ax, scenario)
    if path is not None:
        ax.plot(path[:, 0], path[:, 1], color="tab:blue", lw=1, alpha=0.6, label="guidance path")
    if start is not None:
        ax.scatter(start[:, 0], start[:, 1], s=12, color="tab:orange", zorder=3, label="start")
    ax.plot(*scenario.goal, marker="*", color="tab:green", ms=12, ls="", label="goal")
    ax.set_aspect("equal")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_title(f"{scenario.name}: {scenario.description}", fontsize=9)
    ax.legend(loc="lower right", fontsize=7)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out


def plot_episode(episode: Any, out: str | Path, outline_every: float = 10.0, title: str = "") -> Path:
    """Trajectories of an episode with the team outline every ``outline_every`` seconds.

    ``episode``: a :class:`FrameSnapshot` taken at its end, or the env itself."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    snap = _snapshot(episode)
    traj = snap.trajectory  # (T, N, 3)
    sc = snap.scenario
    (x0, y0), (x1, y1) = sc.bounds
    lo = np.minimum(traj[..., :2].reshape(-1, 2).min(0), snap.path.min(0)) - 1.5
    hi = np.maximum(traj[..., :2].reshape(-1, 2).max(0), snap.path.max(0)) + 1.5
    lo, hi = np.maximum(lo, [x0, y0]), np.minimum(hi, [x1, y1])
    fig, ax = plt.subplots(figsize=(8.0, max(2.5, 8.0 * (hi[1] - lo[1]) / (hi[0] - lo[0]))))
    _draw_obstacles(ax, sc)
    ax.plot(snap.path[:, 0], snap.path[:, 1], color="tab:blue", lw=1, alpha=0.4, ls="--", label="guidance path")
    every = max(1, int(round(outline_every / snap.dt)))
    for t in list(range(0, len(traj), every)) + [len(traj) - 1]:
        pts = traj[t, :, :2]
        c = pts.mean(0)
        order = np.argsort(np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0]))
        ring = np.vstack([pts[order], pts[order][:1]])
        ax.plot(ring[:, 0], ring[:, 1], color="0.5", lw=0.8)
    for i in range(traj.shape[1]):
        col = np.array(_COLORS[i % len(_COLORS)]) / 255
        ax.plot(traj[:, i, 0], traj[:, i, 1], color=col, lw=1.2, label=f"robot_{i}" if i < 6 else None)
        ax.plot(traj[-1, i, 0], traj[-1, i, 1], "o", color=col, ms=4)
    ax.plot(*snap.goal, marker="*", color="tab:green", ms=12, ls="")
    ax.set_aspect("equal")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_title(title or sc.name, fontsize=9)
    ax.legend(loc="best", fontsize=7)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out


def save_gif(frames: list, out: str | Path, fps: int = 10, max_side: int = 480) -> Path:
    """Write ``uint8 (H, W, 3)`` frames as an animated GIF (Pillow), downscaled to ``max_side``."""
    from PIL import Image

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    imgs = []
    for f in frames:
        im = Image.fromarray(np.asarray(f, dtype=np.uint8))
        scale = max_side / max(im.size)
        if scale < 1:
            im = im.resize((max(1, int(im.size[0] * scale)), max(1, int(im.size[1] * scale))), Image.BILINEAR)
        imgs.append(im.convert("P", palette=Image.ADAPTIVE, colors=64))
    if not imgs:
        raise ValueError("save_gif: no frames")
    imgs[0].save(out, save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0, optimize=True)
    return out
