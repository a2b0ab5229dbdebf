"""Tracing a stalled episode: where the team stopped making progress, and why.

``deform diagnose --scenario obstacle_rich --seed 5 [--policy deform] [--out DIR]`` runs one
episode with :class:`StallTrace` and prints each *stall*: a window of at least ``window_s``
seconds in which the team's centroid advanced less than ``min_progress`` m along the
guidance path, before the goal was reached.  For every robot far from its slot in a stall it
gives its mode, clearance, distance to its slot, and how often the straight line from the
robot to its slot crossed an obstacle point the team had seen (a slot behind a wall); and the
assignment events of the window.  With ``--out`` it writes the per-step trace
(``<scenario>_<seed>_trace.json``), the episode report and a video of the episode.

This is a diagnosis tool of the experiments layer: it reads the env's ground truth (the
guidance path, clearances) to describe what happened, and the policy's public state (its
intended slots and modes, ``memory`` and ``assign_log`` where it has them); the policies
themselves never see the map.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["StallTrace", "Stall", "segment_blocked", "failure_cause", "diagnose", "trace_failure"]


def segment_blocked(a: np.ndarray, b: np.ndarray, points: np.ndarray, radius: float) -> bool:
    """Whether the segment ``a``-``b`` passes within ``radius`` (m) of any of ``points (K, 2)``."""
    pts = np.asarray(points, float).reshape(-1, 2)
    if len(pts) == 0:
        return False
    d = b - a
    L2 = float(d @ d)
    t = np.clip(((pts - a) @ d) / L2, 0.0, 1.0) if L2 > 1e-12 else np.zeros(len(pts))
    near = a + t[:, None] * d
    # points at the segment's ends (the robot's own surroundings, the slot's) do not count
    inner = (t > 1e-6) & (t < 1 - 1e-6)
    return bool(np.any(inner & (np.linalg.norm(pts - near, axis=1) < radius)))


@dataclass
class Stall:
    """A window without progress: ``start``/``end`` (s), the laggards (robot index -> facts) and
    the assignment events in the window."""

    start: float
    end: float
    progress: float
    laggards: dict[int, dict[str, Any]] = field(default_factory=dict)
    assignments: list[tuple[float, str]] = field(default_factory=list)
    formations: list[str] = field(default_factory=list)

    def describe(self) -> str:
        lines = [f"stall {self.start:.1f}-{self.end:.1f} s: the centroid advanced {self.progress:.2f} m along the path; "
                 f"formations {' -> '.join(dict.fromkeys(self.formations))}; "
                 f"assignments {', '.join(f'{t:.1f} s ({r})' for t, r in self.assignments) or 'none'}"]
        for i, f in sorted(self.laggards.items()):
            modes = ", ".join(f"{m} {100 * s:.0f} %" for m, s in f["modes"].items())
            lines.append(f"  robot {i}: {f['distance']:.2f} m from its slot (median), clearance {f['clearance']:.2f} m (min), "
                         f"moved {f['moved']:.2f} m; line to the slot crosses a seen obstacle {100 * f['blocked']:.0f} % of the time; modes: {modes}")
        return "\n".join(lines)


class StallTrace:
    """A rollout hook that records, every step, the team's progress along the guidance path and,
    per robot, its mode, obstacle clearance (gap, m), its slot, the distance to it and whether
    the straight line to it crosses a seen obstacle point (see the module docstring).

    Args:
        policy: the policy being run (read for ``memory`` and ``assign_log`` if it has them).
        window_s: the shortest stall, s.
        min_progress: less progress than this along the path in ``window_s`` is a stall, m.
        lag: a robot this far from its slot is a laggard, m.
    """

    def __init__(self, policy: Any, window_s: float = 10.0, min_progress: float = 0.3, lag: float = 0.5) -> None:
        self.policy, self.window_s, self.min_progress, self.lag = policy, window_s, min_progress, lag
        self.rows: list[dict[str, Any]] = []

    def on_step(self, env: Any, step: Any) -> None:
        p = env.world.positions
        s = float(env.path.project(p.mean(axis=0)[None], None, 0.0, 0.0)[0])
        tgt = step.target or {}
        slots = tgt.get("positions")
        modes = tgt.get("modes")
        memory = getattr(self.policy, "memory", None)
        seen = memory.points() if memory is not None and hasattr(memory, "points") else np.zeros((0, 2))
        state = env.state()[: 5 * len(p)].reshape(-1, 5)  # x, y, heading, v, w per robot
        robots = []
        for i, a in enumerate(env.possible_agents):
            info = step.infos.get(a, {})
            r = {"pos": p[i].round(3).tolist(), "v": round(float(state[i, 3]), 3), "w": round(float(state[i, 4]), 3),
                 "clearance": float(info.get("clearance", np.nan)), "mode": modes[i] if modes else "-"}
            if slots is not None:
                g = np.asarray(slots[i], float)
                r["slot"] = g.round(3).tolist()
                r["distance"] = float(np.linalg.norm(g - p[i]))
                r["blocked"] = segment_blocked(p[i], g, seen, env.robot.radius)
            robots.append(r)
        self.rows.append({"t": round(step.index * env.physics_config.dt, 3), "s": s, "formation": tgt.get("name", ""), "heading": tgt.get("heading"),
                          "leader": tgt.get("leader"), "robots": robots})

    def stalls(self) -> list[Stall]:
        """The stall windows of the episode (merged where they overlap)."""
        if not self.rows:
            return []
        t = np.array([r["t"] for r in self.rows])
        s = np.array([r["s"] for r in self.rows])
        dt = t[1] - t[0] if len(t) > 1 else 0.1
        k = max(1, int(round(self.window_s / dt)))
        windows: list[list[int]] = []
        for j in range(k, len(t)):
            if s[j] - s[j - k] < self.min_progress:
                if windows and windows[-1][1] >= j - k:
                    windows[-1][1] = j
                else:
                    windows.append([j - k, j])
        log = getattr(self.policy, "assign_log", [])
        out = []
        for a, b in windows:
            rows = self.rows[a : b + 1]
            st = Stall(float(t[a]), float(t[b]), float(s[b] - s[a]), formations=[r["formation"] for r in rows])
            st.assignments = [(float(tt), str(reason)) for tt, reason in log if t[a] <= tt <= t[b]]
            for i in range(len(rows[0]["robots"])):
                dist = np.array([r["robots"][i].get("distance", np.nan) for r in rows])
                if not np.isfinite(dist).any() or np.nanmedian(dist) < self.lag:
                    continue
                modes = [r["robots"][i]["mode"] for r in rows]
                pos = np.array([r["robots"][i]["pos"] for r in rows])
                st.laggards[i] = {
                    "distance": float(np.nanmedian(dist)),
                    "clearance": float(np.nanmin([r["robots"][i]["clearance"] for r in rows])),
                    "moved": float(np.linalg.norm(pos[-1] - pos[0])),
                    "blocked": float(np.mean([bool(r["robots"][i].get("blocked")) for r in rows])),
                    "modes": {m: modes.count(m) / len(modes) for m in dict.fromkeys(modes)},
                }
            out.append(st)
        return out


#: the causes :func:`failure_cause` names, in the order it tries them
CAUSES = {
    "held in avoidance": "a robot far from its slot stays in avoidance mode and stands",
    "slot behind an obstacle": "a robot far from its slot, whose straight line to it crosses a seen obstacle",
    "robot stuck": "a robot far from its slot stands, in formation mode",
    "moving without progress": "the robots far from their slots move, the team makes no progress",
    "formation stands": "every robot is near its slot, and the team makes no progress",
    "slow": "no stall lasts to the end: the team was too slow for the time limit",
}


def failure_cause(stalls: list[Stall], end: float, dt: float = 0.1, held: float = 0.8, still: float = 0.5, blocked: float = 0.5) -> tuple[str, Stall | None, int | None]:
    """Why an episode that did not reach the goal failed, from its stalls: ``(cause, stall, robot)``.

    The stall that decides is the one lasting to the episode's ``end`` (s, within ``2 dt``); its
    laggards are tried in index order against the causes of :data:`CAUSES`, in that order: in
    avoidance mode at least ``held`` of the stall and moved less than ``still`` m; its line to
    the slot crossing a seen obstacle at least ``blocked`` of the stall; moved less than
    ``still`` m; any laggard; none.  ``robot`` is the laggard that decided (None for the last
    two).  Without such a stall the cause is ``"slow"``.
    """
    last = next((st for st in reversed(stalls) if st.end >= end - 2 * dt), None)
    if last is None:
        return "slow", None, None
    lag = sorted(last.laggards.items())
    tests = (
        ("held in avoidance", lambda f: f["modes"].get("avoidance", 0.0) >= held and f["moved"] < still),
        ("slot behind an obstacle", lambda f: f["blocked"] >= blocked),
        ("robot stuck", lambda f: f["moved"] < still),
    )
    for cause, test in tests:
        for i, f in lag:
            if test(f):
                return cause, last, i
    return ("moving without progress" if lag else "formation stands"), last, None


def diagnose(scenario: str, seed: int, policy: str = "deform", num_robots: int = 4, out: str | None = None, max_cycles: int | None = None) -> dict[str, Any]:
    """Run one episode with a :class:`StallTrace`; returns the metrics, the stalls, the
    assignment log and, if the goal was not reached, ``cause`` (:func:`failure_cause`: the
    cause, the robot and the stall that decided it); writes the trace, report and video with ``out``."""
    from deform_env import parallel_env
    from deform_env.figures import EpisodeTrace, plot_report
    from deform_env.registry import make_policy
    from deform_env.rollout import rollout
    from deform_env.video import VideoRecorder

    env = parallel_env(scenario=scenario, num_robots=num_robots, max_cycles=max_cycles, render_mode="rgb_array" if out else None, camera="follow")
    pol = make_policy(policy)
    trace, report = StallTrace(pol), EpisodeTrace()
    hooks: list[Any] = [trace, report]
    stem = f"{Path(str(scenario)).stem}_{seed}"
    if out:
        hooks.append(VideoRecorder(Path(out) / f"{stem}.mp4", every=2, fps=20))
    ep = rollout(env, pol, seed, hooks=hooks)
    stalls = trace.stalls()
    result = {"metrics": ep.metrics, "stalls": stalls, "assign_log": list(getattr(pol, "assign_log", []))}
    if not ep.metrics.get("reached_goal"):
        cause, stall, robot = failure_cause(stalls, float(ep.metrics["time"]), env.physics_config.dt)
        result["cause"] = {"cause": cause, "robot": robot, "stall": stall}
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / f"{stem}_trace.json").write_text(json.dumps(trace.rows))
        result["report"] = str(plot_report(report, env, Path(out) / f"{stem}_report.png", title=f"{policy} on {scenario}, seed {seed}"))
    env.close()
    return result


def trace_failure(row: dict[str, Any]) -> dict[str, Any]:
    """Replay the failed episode of a sweep row (``policy``, ``scenario``, ``seed``,
    ``num_robots``, ``max_cycles``) with :func:`diagnose` and describe why it failed.

    Returns the episode's key, the row's and the running code versions, ``replay_matches``
    (steps, time, contacts and the closest pair equal to the row's, exactly), the
    :func:`failure_cause` and its robot, and the stall lasting to the end with its laggards
    (one line of ``benchmarks/trace_failures.py``'s ``traces.jsonl``)."""
    from deform_env.provenance import code_version

    r = diagnose(row["scenario"], int(row["seed"]), row["policy"], int(row["num_robots"]), None, row.get("max_cycles"))
    m = r["metrics"]
    fields = ("steps", "time", "collisions", "min_pair_distance")
    c = r.get("cause", {"cause": "none: the replay reached the goal", "robot": None, "stall": None})
    cause, stall, robot = c["cause"], c["stall"], c["robot"]
    out: dict[str, Any] = {k: row[k] for k in ("policy", "scenario", "seed", "num_robots", "max_cycles")}
    out.update(row_code_version=row.get("code_version"), code_version=code_version(),
               replay_matches=all(m.get(k) == row.get(k) for k in fields), replay={k: m.get(k) for k in fields},
               reached_goal=bool(m.get("reached_goal")), cause=cause, robot=robot, stalls=len(r["stalls"]))
    if stall is not None:
        out["stall"] = {
            "start": stall.start, "end": stall.end, "progress": round(stall.progress, 3),
            "formations": list(dict.fromkeys(stall.formations)), "assignments": len(stall.assignments),
            "laggards": {str(i): {k: (round(v, 3) if isinstance(v, float) else {mode: round(x, 3) for mode, x in v.items()}) for k, v in f.items()}
                         for i, f in sorted(stall.laggards.items())},
        }
    return out
