"""Frames of an episode (pygame-ce), for a window, an array or a video.

:class:`Renderer` draws a :class:`FrameSnapshot` (``env.snapshot()``: copies of what a frame
shows, so the renderer never reads the env).  A frame shows, at ``size`` pixels (default
1280 x 720, for a talk):

* the obstacles, the bounds, the guidance path, the goal and its arrival circle;
* the robots to scale, as discs in their colour with a heading tick and their index;
* the team outline (the robots joined around their centroid);
* the policy's intended slots (rings in each robot's colour) with a line from each robot to
  its slot, when the policy reports a formation (``env.set_intended_formation``);
* trails of the last ``trail_s`` seconds, and optionally the lidar and depth rays
  (``draw_rays=True`` on the env);
* a heads-up line: time, formation, mode (formation / avoidance / recovery, per robot when
  the policy reports modes), the smallest centre distance between two robots, and the
  collision events so far;
* with ``camera="follow"``, the view frames the team with a margin and moves smoothly, and a
  small map of the whole world (the view drawn on it as a rectangle) sits in a corner.
  ``camera="world"`` shows the whole world.

``render`` returns ``uint8 (H, W, 3)`` in ``rgb_array`` mode; in ``human`` mode it opens a
window on the first call and paces the frames at ``fps`` (10 frames/s, one per 0.1 s control
step: real time).  Headless machines: ``SDL_VIDEODRIVER=dummy``.

The matplotlib figures live in :mod:`deform_env.figures` (re-exported here); video files in
:mod:`deform_env.video`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .figures import plot_episode, plot_report, plot_scenario
from .frame import ROBOT_COLORS, FrameSnapshot, snapshot_of
from .geometry import box_corners

__all__ = ["FrameSnapshot", "Renderer", "ROBOT_COLORS", "snapshot_of", "plot_episode", "plot_report", "plot_scenario"]

_OBSTACLE = (70, 70, 70)
_BACKGROUND = (255, 255, 255)
_PATH = (150, 190, 255)
_GOAL = (40, 170, 60)
_TEXT = (20, 20, 20)


class _View:
    """A world-to-pixel map: ``scale`` px/m, ``center`` (m) at the middle of a ``size`` frame."""

    def __init__(self, size: tuple[int, int], center: np.ndarray, scale: float, offset: tuple[int, int] = (0, 0)) -> None:
        self.size, self.center, self.scale, self.offset = size, np.asarray(center, float), float(scale), offset

    def px(self, p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, float)
        w, h = self.size
        x = (p[..., 0] - self.center[0]) * self.scale + w / 2 + self.offset[0]
        y = (self.center[1] - p[..., 1]) * self.scale + h / 2 + self.offset[1]
        return np.stack([x, y], -1)

    def bounds(self) -> np.ndarray:
        """The world rectangle ``[[x0, y0], [x1, y1]]`` the view shows, m."""
        half = np.array(self.size, float) / (2 * self.scale)
        return np.array([self.center - half, self.center + half])


def _fit(bounds: np.ndarray, size: tuple[int, int], fill: float = 1.0) -> tuple[np.ndarray, float]:
    """Centre and scale that show the rectangle ``bounds`` inside ``size`` pixels (``fill``: fraction used)."""
    (x0, y0), (x1, y1) = bounds
    scale = fill * min(size[0] / max(x1 - x0, 1e-6), size[1] / max(y1 - y0, 1e-6))
    return np.array([(x0 + x1) / 2, (y0 + y1) / 2]), scale


class Renderer:
    """Draws :class:`FrameSnapshot` frames with pygame (see the module docstring).

    Args:
        mode: ``"rgb_array"`` or ``"human"``.
        fps: frame rate of the human window, frames/s (10: real time at one frame per step).
        size: ``(width, height)`` of the frame, pixels.
        camera: ``"world"`` (the whole world) or ``"follow"`` (the team, with an inset map).
        margin: follow camera: free space kept around the team and its slots, m.
        smoothing: follow camera: the fraction of the way to the new framing moved per frame.
        trail_s: length of the trails, s (0: none).
        inset: follow camera: draw the inset map of the whole world.

    Raises:
        ValueError: an unknown mode or camera, or a frame smaller than 64 x 64.
    """

    def __init__(self, mode: str = "rgb_array", fps: int = 10, size: tuple[int, int] = (1280, 720), camera: str = "world",
                 margin: float = 1.5, smoothing: float = 0.25, trail_s: float = 5.0, inset: bool = True) -> None:
        if mode not in ("rgb_array", "human"):
            raise ValueError(f"render mode must be 'rgb_array' or 'human', got {mode!r}")
        if camera not in ("world", "follow"):
            raise ValueError(f"camera must be 'world' or 'follow', got {camera!r}")
        size = (int(size[0]), int(size[1]))
        if min(size) < 64:
            raise ValueError(f"frame size must be at least 64 x 64 pixels, got {size}")
        import pygame

        self.pygame = pygame
        self.mode, self.fps, self.size, self.camera = mode, fps, size, camera
        self.margin, self.smoothing, self.trail_s, self.inset = margin, smoothing, trail_s, inset
        self.window = None
        self.clock = None
        self.view: _View | None = None
        self.inset_rect: tuple[int, int, int, int] | None = None
        self._fonts: dict[int, Any] = {}

    # ------------------------------------------------------------------------------ camera
    def _frame_view(self, f: FrameSnapshot) -> _View:
        bounds = np.asarray(f.scenario.bounds, float)
        if self.camera == "world":
            center, scale = _fit(bounds, self.size, 0.98)
            self.view = _View(self.size, center, scale)
            return self.view
        pts = f.positions if f.intended is None else np.vstack([f.positions, f.intended])
        lo, hi = pts.min(axis=0) - self.margin, pts.max(axis=0) + self.margin
        center, scale = _fit(np.array([lo, hi]), self.size)
        world_center, world_scale = _fit(bounds, self.size, 0.98)
        scale = max(scale, world_scale)  # never zoom out beyond the whole world
        if self.view is not None and f.steps > 0:
            a = self.smoothing
            center = self.view.center + a * (center - self.view.center)
            scale = float(np.exp(np.log(self.view.scale) + a * (np.log(scale) - np.log(self.view.scale))))
        self.view = _View(self.size, center, scale)
        return self.view

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates ``(..., 2)`` (x right, y down) of world points in the last frame."""
        if self.view is None:
            raise RuntimeError("project() before the first render()")
        return self.view.px(points)

    # ------------------------------------------------------------------------------ drawing
    def _font(self, px: int):
        if px not in self._fonts:
            self.pygame.font.init()
            self._fonts[px] = self.pygame.font.Font(None, px)
        return self._fonts[px]

    def _world(self, surf, view: _View, f: FrameSnapshot, detail: bool = True) -> None:
        pg, s = self.pygame, view.scale
        for ob in f.scenario.obstacles:
            if ob.kind == "wall":
                a, b = view.px(ob.a), view.px(ob.b)
                wpx = max(1, int(round(ob.thickness * s)))
                pg.draw.line(surf, _OBSTACLE, a, b, wpx)
                for q in (a, b):
                    pg.draw.circle(surf, _OBSTACLE, q, max(1, wpx / 2))
            elif ob.kind == "box":
                c = box_corners(np.asarray(ob.center), (0.5 * ob.size[0], 0.5 * ob.size[1]), np.radians(ob.yaw_deg))
                pg.draw.polygon(surf, _OBSTACLE, [tuple(q) for q in view.px(c)])
            else:
                pg.draw.circle(surf, _OBSTACLE, view.px(ob.center), max(1, ob.radius * s))
        (x0, y0), (x1, y1) = f.scenario.bounds
        corners = view.px(np.array([[x0, y1], [x1, y1], [x1, y0], [x0, y0]]))
        pg.draw.lines(surf, (0, 0, 0), True, [tuple(q) for q in corners], 2 if detail else 1)
        path = view.px(f.path)
        if len(path) >= 2:
            pg.draw.lines(surf, _PATH, False, [tuple(q) for q in path], 3 if detail else 1)
        g = view.px(f.goal)
        pg.draw.circle(surf, _GOAL, g, max(2, f.goal_radius * s), 2 if detail else 1)
        pg.draw.circle(surf, _GOAL, g, 5 if detail else 2)

    def _team(self, surf, view: _View, f: FrameSnapshot) -> None:
        pg, s = self.pygame, view.scale
        p, h, n = f.positions, f.headings, len(f.positions)
        r_px = max(6.0, f.radius * s)
        if self.trail_s > 0 and len(f.trajectory) > 1:
            k = max(2, int(round(self.trail_s / f.dt)) + 1)
            tail = f.trajectory[-k:, :, :2]
            for i in range(n):
                col = tuple(int(0.45 * c + 0.55 * 255) for c in ROBOT_COLORS[i % 10])
                pg.draw.lines(surf, col, False, [tuple(q) for q in view.px(tail[:, i])], max(2, int(r_px / 4)))
        for rays, col in ((f.lidar, (255, 205, 205)), (f.depth, (200, 205, 255))):
            if rays is not None:
                ranges, offsets = rays
                ang = h[:, None] + offsets[None]
                ends = p[:, None, :] + ranges[..., None] * np.stack([np.cos(ang), np.sin(ang)], -1)
                for i in range(n):
                    o = view.px(p[i])
                    for e in view.px(ends[i]):
                        pg.draw.line(surf, col, o, e, 1)
        if n >= 3:
            c = p.mean(axis=0)
            order = np.argsort(np.arctan2(p[:, 1] - c[1], p[:, 0] - c[0]))
            pg.draw.lines(surf, (150, 150, 150), True, [tuple(q) for q in view.px(p[order])], 2)
        elif n == 2:
            pg.draw.line(surf, (150, 150, 150), view.px(p[0]), view.px(p[1]), 2)
        if f.intended is not None and len(f.intended) == n:
            for i in range(n):
                col = ROBOT_COLORS[i % 10]
                q = view.px(f.intended[i])
                pg.draw.line(surf, col, view.px(p[i]), q, 2)
                pg.draw.circle(surf, col, q, r_px, max(2, int(r_px / 5)))
        font = self._font(max(14, int(r_px * 1.3)))
        for i in range(n):
            col = ROBOT_COLORS[i % 10]
            c = view.px(p[i])
            pg.draw.circle(surf, col, c, r_px)
            tip = view.px(p[i] + 1.5 * max(f.radius, r_px / s) * np.array([np.cos(h[i]), np.sin(h[i])]))
            pg.draw.line(surf, (0, 0, 0), c, tip, max(2, int(r_px / 4)))
            if r_px >= 9:
                label = font.render(str(i), True, (255, 255, 255))
                surf.blit(label, label.get_rect(center=(int(c[0]), int(c[1]))))

    def _hud(self, surf, f: FrameSnapshot) -> None:
        pg = self.pygame
        w, _ = self.size
        px = max(16, min(34, w // 45))
        font = self._font(px)
        if f.modes:
            counts = {m: f.modes.count(m) for m in ("formation", "avoidance", "recovery") if m in f.modes}
            mode = ", ".join(f"{m} {k}" if len(counts) > 1 else m for m, k in counts.items())
        else:
            mode = "-"
        d = "-" if not np.isfinite(f.min_pair_distance) else f"{f.min_pair_distance:.2f} m"
        text = f"t = {f.time:5.1f} s    formation: {f.formation or '-'}    mode: {mode}    min pair distance: {d}    collisions: {f.collisions}"
        label = font.render(text, True, _TEXT)
        bar = pg.Rect(0, 0, w, label.get_height() + 12)
        pg.draw.rect(surf, (245, 245, 245), bar)
        pg.draw.line(surf, (200, 200, 200), (0, bar.height), (w, bar.height), 1)
        surf.blit(label, (10, 6))
        name = self._font(max(14, px - 4)).render(f.scenario.name, True, (110, 110, 110))
        surf.blit(name, (w - name.get_width() - 10, bar.height + 6))

    def _inset(self, surf, f: FrameSnapshot, main: _View) -> None:
        pg = self.pygame
        w, h = self.size
        bounds = np.asarray(f.scenario.bounds, float)
        ext = bounds[1] - bounds[0]
        iw = int(w * 0.24)
        ih = int(min(h * 0.35, iw * ext[1] / max(ext[0], 1e-6)))
        iw = int(min(iw, ih * ext[0] / max(ext[1], 1e-6))) if ih < h * 0.35 else iw
        x0, y0 = w - iw - 12, h - ih - 12
        rect = pg.Rect(x0, y0, iw, ih)
        pg.draw.rect(surf, (250, 250, 250), rect)
        center, scale = _fit(bounds, (iw, ih), 0.96)
        view = _View((iw, ih), center, scale, (x0, y0))
        clip = surf.get_clip()
        surf.set_clip(rect)
        self._world(surf, view, f, detail=False)
        for i, q in enumerate(view.px(f.positions)):
            pg.draw.circle(surf, ROBOT_COLORS[i % 10], q, 3)
        (a, b) = main.bounds()
        corners = view.px(np.array([[a[0], b[1]], [b[0], b[1]], [b[0], a[1]], [a[0], a[1]]]))
        pg.draw.lines(surf, (220, 30, 30), True, [tuple(q) for q in corners], 2)
        surf.set_clip(clip)
        pg.draw.rect(surf, (60, 60, 60), rect, 2)
        self.inset_rect = (x0, y0, iw, ih)

    def render(self, frame: FrameSnapshot) -> np.ndarray | None:
        """Draw one frame: the array in ``rgb_array`` mode, None in ``human`` mode."""
        pg = self.pygame
        view = self._frame_view(frame)
        surf = pg.Surface(self.size)
        surf.fill(_BACKGROUND)
        self._world(surf, view, frame)
        self._team(surf, view, frame)
        self.inset_rect = None
        if self.camera == "follow" and self.inset:
            self._inset(surf, frame, view)
        self._hud(surf, frame)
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
