"""Video files of an episode: MP4 through imageio's ffmpeg plugin, GIF (Pillow) as the fallback.

:class:`VideoRecorder` is a rollout hook that renders a frame after the reset and after every
``every``-th step and writes it at once (the episode is never held in memory).  The video
plays at ``fps`` frames per second; with the default ``fps=10`` and ``every=1`` that is one
frame per 0.1 s control step, real time.  ``.mp4`` needs ``imageio`` with
``imageio-ffmpeg`` (installed with deform-env); without them, or for a ``.gif`` path, frames
are written as an animated GIF.

The env must render arrays: ``render_mode="rgb_array"``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["VideoRecorder", "mp4_available"]


def mp4_available() -> bool:
    """Whether imageio and its ffmpeg plugin are installed."""
    try:
        import imageio.v2  # noqa: F401
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return False
    return True


class _GifWriter:
    """Frames to an animated GIF, palette-reduced as they come."""

    def __init__(self, path: Path, fps: float) -> None:
        self.path, self.fps, self.frames = path, fps, []

    def append_data(self, frame: np.ndarray) -> None:
        from PIL import Image

        self.frames.append(Image.fromarray(np.asarray(frame, np.uint8)).convert("P", palette=Image.ADAPTIVE, colors=128))

    def close(self) -> None:
        if not self.frames:
            raise ValueError("no frames to write")
        self.frames[0].save(self.path, save_all=True, append_images=self.frames[1:], duration=int(round(1000 / self.fps)), loop=0, optimize=True)


class VideoRecorder:
    """A rollout hook that writes the episode as a video (see the module docstring).

    Args:
        path: ``.mp4`` or ``.gif``; an ``.mp4`` path becomes ``.gif`` when the ffmpeg plugin is missing.
        fps: frames per second of the file (10 with ``every=1``: real time).
        every: render every ``every``-th step.

    Attributes:
        path: the file actually written; frames: frames written so far.
    """

    def __init__(self, path: str | Path, fps: float = 10.0, every: int = 1) -> None:
        path = Path(path)
        if path.suffix.lower() not in (".mp4", ".gif"):
            raise ValueError(f"video path must end in .mp4 or .gif, got {str(path)!r}")
        if path.suffix.lower() == ".mp4" and not mp4_available():
            path = path.with_suffix(".gif")
        self.path, self.fps, self.every = path, float(fps), max(1, int(every))
        self.frames = 0
        self._writer: Any = None

    def _open(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.suffix.lower() == ".mp4":
            import imageio.v2 as imageio

            self._writer = imageio.get_writer(self.path, fps=self.fps, codec="libx264", quality=7, macro_block_size=8, ffmpeg_log_level="error")
        else:
            self._writer = _GifWriter(self.path, self.fps)

    def _write(self, env: Any) -> None:
        frame = env.render()
        if frame is None:
            raise ValueError("VideoRecorder needs an env with render_mode='rgb_array'")
        if self._writer is None:
            self._open()
        self._writer.append_data(frame)
        self.frames += 1

    def on_reset(self, env: Any, obs: dict, infos: dict) -> None:
        self._write(env)

    def on_step(self, env: Any, step: Any) -> None:
        if step.index % self.every == 0 or not env.agents:
            self._write(env)

    def on_end(self, env: Any, episode: Any) -> None:
        self.close()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
