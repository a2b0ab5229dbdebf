"""Pixel checks shared by the rendering tests: is each robot drawn in its colour where it is?"""

from __future__ import annotations

import numpy as np

from deform_env.frame import ROBOT_COLORS

MIN_DISC_PX = 6.0  # Renderer._team draws a robot at least 6 px in radius, to scale above that


def disc_share(frame: np.ndarray, center: np.ndarray, radius_px: float, color) -> float:
    """Share of the pixels within 0.7 radius of ``center`` that have ``color`` (+- 40 per channel)."""
    h, w, _ = frame.shape
    yy, xx = np.mgrid[0:h, 0:w]
    inside = (xx - center[0]) ** 2 + (yy - center[1]) ** 2 <= (0.7 * radius_px) ** 2
    close = np.all(np.abs(frame.astype(int) - np.array(color)) <= 40, axis=-1)
    return float(close[inside].mean()) if inside.any() else 0.0


def assert_robots_drawn(frame: np.ndarray, renderer, positions: np.ndarray, radius: float) -> np.ndarray:
    """Every robot i is a disc of ``ROBOT_COLORS[i % 10]`` at its position projected by the
    renderer's own world-to-pixel map (``renderer.project``, the view of the last frame it drew);
    returns the pixel centres ``(N, 2)``."""
    h, w, _ = frame.shape
    px = renderer.project(np.asarray(positions, float))
    radius_px = drawn_radius_px(renderer, radius)
    for i, c in enumerate(px):
        assert 0 <= c[0] < w and 0 <= c[1] < h, f"robot {i} at {c} is outside the frame"
        share = disc_share(frame, c, radius_px, ROBOT_COLORS[i % 10])
        assert share > 0.5, f"robot {i} is not drawn in its colour at {c} ({share:.0%} of the disc)"
    return px


def drawn_radius_px(renderer, radius: float) -> float:
    """The radius (px) of a robot disc in the renderer's last frame."""
    return max(MIN_DISC_PX, radius * renderer.view.scale)


def below_hud(frame: np.ndarray, rows: int = 60) -> np.ndarray:
    """The frame without its top ``rows`` (the heads-up line, whose clock changes every frame)."""
    return frame[rows:]
