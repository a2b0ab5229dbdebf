"""Figures of scenarios and episodes (matplotlib, Agg).

* :func:`plot_scenario` — a world: obstacles, start positions, guidance path, goal;
* :func:`plot_episode` — the trajectories with the team outline at intervals (Figs. 8/9a);
* :func:`plot_report` — one multi-panel figure of an episode (trajectories, formation errors
  with the switches, safety against d_safe, the formation timeline), from the
  :class:`EpisodeTrace` hook of :func:`deform_env.rollout.rollout`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .episode import D_SAFE
from .frame import ROBOT_COLORS, FrameSnapshot, snapshot_of
from .geometry import box_corners
from .metrics import formation_distance_error, similarity_error

__all__ = ["plot_scenario", "plot_episode", "plot_report", "draw_trajectories", "EpisodeTrace"]


def _robot_color(i: int) -> tuple[int, int, int]:
    return ROBOT_COLORS[i % len(ROBOT_COLORS)]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, out: str | Path, dpi: int) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi, bbox_inches="tight")
    _pyplot().close(fig)
    return out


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
    plt = _pyplot()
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
    return _save(fig, out, 110)


def _extent(snap: FrameSnapshot) -> tuple[np.ndarray, np.ndarray]:
    """The trajectories and the guidance path with a 1.5 m margin, inside the bounds: ``(lo, hi)``, m."""
    traj = snap.trajectory[..., :2].reshape(-1, 2)
    (x0, y0), (x1, y1) = snap.scenario.bounds
    lo = np.maximum(np.minimum(traj.min(0), snap.path.min(0)) - 1.5, [x0, y0])
    hi = np.minimum(np.maximum(traj.max(0), snap.path.max(0)) + 1.5, [x1, y1])
    return lo, hi


def draw_trajectories(ax, snap: FrameSnapshot, outline_every: float = 10.0, legend: bool = True) -> None:
    """Trajectories of ``snap.trajectory`` on ``ax``, with the team outline every ``outline_every`` s."""
    traj = snap.trajectory  # (T, N, 3)
    sc = snap.scenario
    lo, hi = _extent(snap)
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
        col = np.array(_robot_color(i)) / 255
        ax.plot(traj[:, i, 0], traj[:, i, 1], color=col, lw=1.2, label=f"robot_{i}" if i < 6 else None)
        ax.plot(traj[-1, i, 0], traj[-1, i, 1], "o", color=col, ms=4)
    ax.plot(*snap.goal, marker="*", color="tab:green", ms=12, ls="")
    ax.set_aspect("equal")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if legend:
        ax.legend(loc="best", fontsize=7)


def plot_episode(episode: Any, out: str | Path, outline_every: float = 10.0, title: str = "") -> Path:
    """Trajectories of an episode with the team outline every ``outline_every`` seconds (the
    paper's Figs. 8/9a).  ``episode``: a :class:`FrameSnapshot` taken at its end, or the env."""
    plt = _pyplot()
    snap = snapshot_of(episode)
    lo, hi = _extent(snap)
    fig, ax = plt.subplots(figsize=(8.0, max(2.5, 8.0 * (hi[1] - lo[1]) / (hi[0] - lo[0]))))
    draw_trajectories(ax, snap, outline_every)
    ax.set_title(title or snap.scenario.name, fontsize=9)
    return _save(fig, out, 120)


class EpisodeTrace:
    """A rollout hook that records what :func:`plot_report` draws, every step: time, the
    smallest robot centre distance, the smallest obstacle gap, the policy's formation and the
    closest library shape; every ``every`` steps (0.5 s, as the paper) E_dist and E_sim against
    the policy's own target (when it reports one)."""

    def __init__(self, every: int = 5) -> None:
        self.every = every
        self.t: list[float] = []
        self.pair: list[float] = []
        self.clearance: list[float] = []
        self.formation: list[str] = []
        self.observed: list[str] = []
        self.t_err: list[float] = []
        self.e_dist: list[float] = []
        self.e_sim: list[float] = []
        self.d_safe = D_SAFE

    def on_step(self, env: Any, step: Any) -> None:
        p = env.world.positions
        t = step.index * env.physics_config.dt
        d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.diag(np.full(len(p), np.inf))
        info = next(iter(step.infos.values()))
        self.t.append(t)
        self.pair.append(float(d.min()))
        self.clearance.append(float(min(i["clearance"] for i in step.infos.values())))
        self.observed.append(info["formation"])
        tgt = step.target
        self.formation.append(tgt.get("name", info["formation"]) if tgt else info["formation"])
        if step.index % self.every == 0 and tgt is not None and tgt.get("positions") is not None:
            goal = np.asarray(tgt["positions"], float)
            self.t_err.append(t)
            self.e_dist.append(formation_distance_error(p, goal))
            self.e_sim.append(similarity_error(p, goal))


def _switches(t: list[float], names: list[str]) -> list[tuple[float, str]]:
    return [(t[k], names[k]) for k in range(1, len(names)) if names[k] != names[k - 1]]


def plot_report(trace: EpisodeTrace, episode: Any, out: str | Path, title: str = "") -> Path:
    """One multi-panel figure of an episode, in the style of the paper's Figs. 8-9.

    Panels: (a) the trajectories with the team outline; (b) E_dist and E_sim against the
    policy's own target over time, formation switches dashed; (c) the smallest robot centre
    distance and the smallest obstacle gap over time, with d_safe; (d) the formation timeline
    (the policy's formation and the library shape closest to the team).

    Args:
        trace: the :class:`EpisodeTrace` hook of the rollout.
        episode: a :class:`FrameSnapshot` at the episode's end, or the env.
        out: the PNG path.
    """
    plt = _pyplot()
    snap = snapshot_of(episode)
    fig = plt.figure(figsize=(13, 8.5))
    gs = fig.add_gridspec(3, 2, height_ratios=[1.0, 1.0, 0.55], width_ratios=[1.15, 1.0], hspace=0.45, wspace=0.22)
    ax_traj = fig.add_subplot(gs[0:2, 0])
    draw_trajectories(ax_traj, snap, legend=True)
    ax_traj.set_title("(a) trajectories, team outline every 10 s", fontsize=10)
    switches = _switches(trace.t, trace.formation)

    ax_err = fig.add_subplot(gs[0, 1])
    ax_err.set_title("(b) formation errors against the own target", fontsize=10)
    if trace.t_err:
        ax_err.plot(trace.t_err, trace.e_dist, color="tab:blue", label="E_dist (m)")
        ax_err.set_ylabel("E_dist (m)", color="tab:blue")
        ax2 = ax_err.twinx()
        ax2.plot(trace.t_err, trace.e_sim, color="tab:orange", label="E_sim")
        ax2.set_ylabel("E_sim", color="tab:orange")
    else:
        ax_err.text(0.5, 0.5, "the policy reports no formation", ha="center", va="center", transform=ax_err.transAxes)
    for t, name in switches:
        ax_err.axvline(t, color="tab:red", ls="--", lw=0.8)
        ax_err.text(t, 1.0, f" {name}", transform=ax_err.get_xaxis_transform(), fontsize=7, rotation=90, va="top", color="tab:red")
    ax_err.set_xlabel("time (s)")

    ax_safe = fig.add_subplot(gs[1, 1], sharex=ax_err)
    ax_safe.set_title("(c) safety", fontsize=10)
    ax_safe.plot(trace.t, trace.pair, color="tab:purple", label="min robot centre distance")
    ax_safe.plot(trace.t, trace.clearance, color="tab:green", label="min obstacle gap")
    ax_safe.axhline(trace.d_safe, color="tab:red", ls=":", lw=1.2, label=f"d_safe = {trace.d_safe} m")
    ax_safe.axhline(0.0, color="k", lw=0.6)
    ax_safe.set_ylabel("m")
    ax_safe.set_xlabel("time (s)")
    ax_safe.legend(fontsize=7, loc="upper right")

    ax_line = fig.add_subplot(gs[2, :])
    ax_line.set_title("(d) formation timeline", fontsize=10)
    names = list(dict.fromkeys(trace.formation + trace.observed))
    cmap = plt.get_cmap("tab10")
    dt = snap.dt
    for row, seq in enumerate((trace.formation, trace.observed)):
        start = 0
        for k in range(1, len(seq) + 1):
            if k == len(seq) or seq[k] != seq[start]:
                ax_line.broken_barh([(trace.t[start] - dt, trace.t[k - 1] - trace.t[start] + dt)], (row - 0.4, 0.8),
                                    color=cmap(names.index(seq[start]) % 10))
                start = k
    ax_line.set_yticks([0, 1], ["policy's formation", "closest library shape"])
    ax_line.set_xlabel("time (s)")
    ax_line.set_ylim(-0.6, 1.6)
    from matplotlib.patches import Patch

    ax_line.legend(handles=[Patch(color=cmap(i % 10), label=n) for i, n in enumerate(names)], fontsize=7, loc="upper left",
                   bbox_to_anchor=(1.0, 1.0))
    fig.suptitle(title or snap.scenario.name, fontsize=11)
    return _save(fig, out, 110)
