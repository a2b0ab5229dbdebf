"""Frames, videos and the episode report: what a researcher puts in a talk."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from frame_checks import assert_robots_drawn, below_hud, disc_share, drawn_radius_px

import deform_env
from deform_env.figures import EpisodeTrace, plot_report
from deform_env.rendering import ROBOT_COLORS, Renderer
from deform_env.rollout import RecordActions, rollout
from deform_env.video import VideoRecorder, mp4_available


def _env(**kw):
    return deform_env.parallel_env(scenario="corridor", render_mode="rgb_array", camera="follow", **kw)


def test_follow_frame_draws_each_robot_in_its_colour_at_its_projected_position():
    env = _env()
    pol = deform_env.make_policy("deform")
    rollout(env, pol, seed=0, hooks=[RecordActions(limit=30)])
    frame = env.render()
    assert frame.shape == (720, 1280, 3)
    r = env.renderer
    px = r.project(env.world.positions)
    radius_px = env.robot.radius * r.view.scale
    assert 2 * radius_px >= 12, f"a robot is {2 * radius_px:.1f} px across"
    for i, c in enumerate(px):
        assert 0 <= c[0] < 1280 and 0 <= c[1] < 720
        assert disc_share(frame, c, radius_px, ROBOT_COLORS[i]) > 0.5, f"robot {i} is not drawn at {c}"
    # and not where no robot is: the frame's corner above the team is background
    assert disc_share(frame, np.array([40.0, 400.0]), radius_px, ROBOT_COLORS[0]) < 0.05


def test_the_follow_frame_has_the_inset_map_and_the_world_frame_has_none():
    env = _env()
    env.reset(seed=0)
    frame = env.render()
    x, y, w, h = env.renderer.inset_rect
    patch = frame[y + 3 : y + h - 3, x + 3 : x + w - 3]
    assert w >= 200 and h >= 60
    assert (np.abs(patch.astype(int) - 250).sum(-1) > 60).mean() > 0.01  # something is drawn in it
    red = np.all(np.abs(patch.astype(int) - np.array([220, 30, 30])) <= 40, axis=-1)
    assert red.sum() > 20  # the view rectangle
    world = deform_env.parallel_env(scenario="corridor", render_mode="rgb_array")
    world.reset(seed=0)
    world.render()
    assert world.renderer.inset_rect is None


def test_frames_of_a_moving_team_show_it_where_it_is():
    """Two frames of a moving team, 3 s apart (world camera, so the view stays put): each shows
    every robot where it is then, the robots have left their old pixels, and the frames differ
    below the heads-up line (whose clock alone would make any two frames differ)."""
    env = deform_env.parallel_env(scenario="corridor", render_mode="rgb_array")
    pol = deform_env.make_policy("path-follower")
    frames, positions, centres = [], [], []

    class Grab:
        def on_step(self, env, step):
            if step.index in (10, 40):
                frames.append(env.render())
                positions.append(env.world.positions.copy())
                centres.append(assert_robots_drawn(frames[-1], env.renderer, positions[-1], env.robot.radius))
            return step.index >= 40

    rollout(env, pol, seed=1, hooks=[Grab()])
    assert len(frames) == 2
    moved = np.linalg.norm(positions[1] - positions[0], axis=1)
    assert np.all(moved > 0.2), f"the team hardly moved: {moved} m"
    radius_px = drawn_radius_px(env.renderer, env.robot.radius)
    assert np.all(np.linalg.norm(centres[1] - centres[0], axis=1) > 2 * radius_px)  # a robot's width or more on screen
    for i, c in enumerate(centres[0]):  # where robot i was, it is no longer drawn
        assert disc_share(frames[1], c, radius_px, ROBOT_COLORS[i]) < 0.2, f"robot {i} is still drawn at its old place"
    changed = np.any(below_hud(frames[0]) != below_hud(frames[1]), axis=-1)
    assert changed.sum() > 200, f"only {changed.sum()} pixels below the heads-up line changed"


def test_renderer_rejects_bad_arguments():
    with pytest.raises(ValueError, match="camera"):
        Renderer(camera="drone")
    with pytest.raises(ValueError, match="at least 64"):
        Renderer(size=(10, 10))
    with pytest.raises(ValueError, match="camera must be"):
        deform_env.parallel_env(scenario="corridor", camera="drone")


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_the_video_has_one_frame_per_step_and_the_reset(tmp_path, suffix):
    if suffix == ".mp4" and not mp4_available():
        pytest.skip("imageio-ffmpeg is not installed")
    env = _env(max_cycles=25, render_size=(320, 192))
    rec = VideoRecorder(tmp_path / f"ep{suffix}", fps=10)
    rollout(env, deform_env.make_policy("path-follower"), seed=0, hooks=[rec])
    assert rec.path.exists() and rec.frames == 26
    if suffix == ".gif":
        from PIL import Image

        with Image.open(rec.path) as im:
            assert im.n_frames == 26 and im.size == (320, 192)
    else:
        import imageio.v2 as imageio

        with imageio.get_reader(rec.path) as reader:
            assert reader.get_meta_data()["fps"] == 10
            assert sum(1 for _ in reader) == 26


def test_the_video_path_must_be_mp4_or_gif(tmp_path):
    with pytest.raises(ValueError, match=r"\.mp4 or \.gif"):
        VideoRecorder(tmp_path / "ep.avi")


def test_the_report_has_its_panels(tmp_path):
    """The report's four panels are there and none is blank: more than 5 % of the saved PNG is
    drawn on, each panel's area of the figure has ink, and the panels plot the trace's own data."""
    import matplotlib.pyplot as plt
    from PIL import Image

    env = deform_env.parallel_env(scenario="corridor", max_cycles=80)
    trace = EpisodeTrace()
    rollout(env, deform_env.make_policy("deform"), seed=0, hooks=[trace])
    figs = []
    orig = plt.close
    plt.close = lambda fig=None: figs.append(fig)  # keep the figure to inspect it
    try:
        out = plot_report(trace, env, tmp_path / "report.png", title="test")
    finally:
        plt.close = orig
    assert out.exists() and out.stat().st_size > 10_000
    fig = figs[0]
    titles = [ax.get_title() for ax in fig.axes]
    panels = {}
    for want in ("(a) trajectories", "(b) formation errors", "(c) safety", "(d) formation timeline"):
        assert any(t.startswith(want) for t in titles), (want, titles)
        panels[want[:3]] = next(ax for ax in fig.axes if ax.get_title().startswith(want))
    safety = panels["(c)"]
    assert any("d_safe" in t.get_text() for t in safety.get_legend().get_texts())
    assert len(trace.e_dist) == 80 // 5 and len(trace.t) == 80
    # the saved picture is not blank
    png = np.asarray(Image.open(out).convert("RGB")).astype(int)
    assert (np.abs(png - 255).sum(-1) > 30).mean() > 0.05
    # each panel's area holds ink beyond its frame and labels (figure pixels, as drawn)
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)
    h = rgb.shape[0]
    for key, ax in panels.items():
        x0, y0, x1, y1 = ax.get_window_extent().extents
        patch = rgb[int(h - y1) + 3 : int(h - y0) - 3, int(x0) + 3 : int(x1) - 3]
        ink = (np.abs(patch - 255).sum(-1) > 60).mean()
        assert ink > 0.01, f"panel {key} is blank ({ink:.2%} of it drawn)"
    # ... and the ink is the episode's data
    traj = env.snapshot().trajectory
    for i, col in enumerate(ROBOT_COLORS[:4]):
        line = next((ln for ln in panels["(a)"].get_lines() if ln.get_label() == f"robot_{i}"), None)
        assert line is not None and np.allclose(line.get_xydata(), traj[:, i, :2]), f"robot {i}'s trajectory is not drawn"
        assert np.allclose(np.array(line.get_color()) * 255, col)
    errors = [ln for ax in fig.axes if ax is panels["(b)"] or ax.bbox.bounds == panels["(b)"].bbox.bounds for ln in ax.get_lines()]
    ys = [np.asarray(ln.get_ydata(), float) for ln in errors]
    assert any(len(y) == 16 and np.allclose(y, trace.e_dist) for y in ys) and any(len(y) == 16 and np.allclose(y, trace.e_sim) for y in ys)
    assert np.ptp(trace.e_dist) > 0  # a curve, not a flat line
    ys = [np.asarray(ln.get_ydata(), float) for ln in safety.get_lines()]
    assert any(len(y) == 80 and np.allclose(y, trace.pair) for y in ys) and any(len(y) == 80 and np.allclose(y, trace.clearance) for y in ys)
    assert len(panels["(d)"].collections) >= 2  # one bar row per timeline
    plt.close(fig)


@pytest.mark.slow
def test_deform_run_writes_video_and_report_with_progress(tmp_path):
    out = subprocess.run([sys.executable, "-m", "deform_lab.cli", "run", "--scenario", "corridor", "--policy", "path-follower",
                          "--max-cycles", "30", "--size", "320x180", "--out", str(tmp_path)], capture_output=True, text=True, check=True)
    assert "sim s" in out.stderr  # the progress bar
    assert (tmp_path / "corridor_report.png").exists() and (tmp_path / "corridor.png").exists()
    assert list(tmp_path.glob("corridor.mp4")) or list(tmp_path.glob("corridor.gif"))
    quiet = subprocess.run([sys.executable, "-m", "deform_lab.cli", "run", "--scenario", "corridor", "--policy", "random", "--max-cycles", "5", "--json"],
                           capture_output=True, text=True, check=True)
    assert "sim s" not in quiet.stderr


_HUMAN = """
import time, numpy as np, deform_env
env = deform_env.parallel_env(scenario="corridor", render_mode="human", render_size=(640, 360), max_cycles=20)
t0 = time.perf_counter()
env.reset(seed=0)
while env.agents:
    env.step({a: np.zeros(2) for a in env.agents})
import pygame
print(pygame.display.get_driver(), pygame.display.get_surface().get_size(), round(time.perf_counter() - t0, 2))
"""


def test_human_mode_opens_a_window_and_keeps_real_time_under_xvfb(tmp_path):
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        pytest.skip("Xvfb is not installed (Debian package xvfb; .ci/run installs it)")
    display = f":{90 + os.getpid() % 9}"
    server = subprocess.Popen([xvfb, display, "-screen", "0", "800x600x24", "-nolisten", "tcp"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.0)
        envvars = {**os.environ, "DISPLAY": display, "SDL_VIDEODRIVER": "x11"}
        out = subprocess.run([sys.executable, "-c", _HUMAN], capture_output=True, text=True, env=envvars, timeout=120)
        assert out.returncode == 0, out.stderr[-2000:]
        driver, size, wall = out.stdout.strip().rsplit(" ", 1)[0].split(" ", 1)[0], out.stdout, float(out.stdout.split()[-1])
        assert driver == "x11" and "(640, 360)" in size
        assert 1.9 <= wall < 6.0, f"21 frames at 10 frames/s took {wall} s"  # real time, not faster
    finally:
        server.terminate()
        server.wait(timeout=10)


def test_rendering_is_not_in_the_step_loop_without_a_render_mode():
    env = deform_env.parallel_env(scenario="corridor", max_cycles=5)
    rollout(env, deform_env.make_policy("random"), seed=0)
    assert env.renderer is None and Path(deform_env.rendering.__file__).exists()
