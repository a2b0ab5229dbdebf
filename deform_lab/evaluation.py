"""Run policies over scenarios x seeds in worker processes; one row of metrics per episode.

``evaluate(policies, scenarios, seeds)`` runs every (policy, scenario, seed) episode — in
``workers`` processes (default: every core), with a progress bar — and returns the rows sorted
by (policy, scenario, seed), so the result does not depend on the number of workers.  A row
holds the env's episode summary (success, time, collisions, clearances, path length, effort,
...) with the time-averaged formation errors of :class:`deform_env.metrics.EpisodeMetrics`
against the policy's own target (``*_own``, when it reports ``intended_formation()``), the
nominal starting formation (``*_nominal``) and the oracle formation for the true free width
(``*_oracle``), and the policy's compute time per step.  An
episode that raises becomes a row with ``ok = False`` and the error; the sweep goes on.

:func:`aggregate` turns rows into a table: mean ± std per (policy, scenario) and the success
rate with its Wilson 95 % interval.  A policy is named by a registry key (see
:func:`deform_env.registry.make_policy`) or ``module:factory``.  Every episode runs through
:func:`deform_env.rollout.rollout`.
"""

from __future__ import annotations

import traceback
from collections.abc import Iterable
from typing import Any

import numpy as np

from deform_env import parallel_env
from deform_env.metrics import wilson_interval
from deform_env.parallel import parallel_map, process_pool
from deform_env.registry import make_policy
from deform_env.rollout import RecordTeam, rollout

__all__ = ["run_episode_row", "evaluate", "aggregate", "format_table", "process_pool"]


def run_episode_row(policy: str, scenario: str, seed: int, num_robots: int = 4, max_cycles: int | None = None, record: bool = False) -> dict[str, Any]:
    """One episode -> one row (never raises: a failure is a row with ``ok=False``).

    With ``record=True`` the row also holds the demonstration: ``row["demo"] = {"obs": (T*N,
    obs_size) float32, "actions": (T*N, 2) float32, "index": (T*N,) robot index}`` — every
    robot's observation and the action the policy gave it, step by step (imitation learning).
    """
    row: dict[str, Any] = {"policy": policy, "scenario": scenario, "seed": int(seed), "num_robots": int(num_robots)}
    try:
        env = parallel_env(scenario=scenario, num_robots=num_robots, max_cycles=max_cycles)
        rec = RecordTeam() if record else None
        ep = rollout(env, make_policy(policy), seed, hooks=[rec] if rec else [])
        row.update({k: v for k, v in ep.metrics.items() if not isinstance(v, list)})
        row["formations"] = "->".join(ep.formations)
        row["oracle_formations"] = "->".join(ep.metrics["oracle_formations"])
        row["policy_ms_mean"] = ep.policy_ms_mean
        row["policy_ms_p95"] = ep.policy_ms_p95
        row["ok"], row["error"] = True, ""
        if rec is not None:
            row["demo"] = rec.arrays()
    except Exception as e:  # recorded, never raised: one bad episode must not stop a sweep
        row["ok"], row["success"] = False, False
        row["error"] = f"{type(e).__name__}: {e}"
        row["traceback"] = traceback.format_exc(limit=5)
    return row


def _job(args: tuple) -> dict[str, Any]:
    return run_episode_row(*args)


def evaluate(
    policies: Iterable[str],
    scenarios: Iterable[str],
    seeds: Iterable[int],
    num_robots: int = 4,
    workers: int | None = None,
    max_cycles: int | None = None,
    progress: bool = True,
    record: bool = False,
) -> list[dict[str, Any]]:
    """Every (policy, scenario, seed) episode; rows sorted by (policy, scenario, seed).

    Args:
        workers: processes (default: ``os.cpu_count()``); 1 runs in this process.
        record: keep each episode's observations and actions in ``row["demo"]`` (see
            :func:`run_episode_row`).
    """
    jobs = [(p, s, int(k), num_robots, max_cycles, record) for p in policies for s in scenarios for k in seeds]
    rows = parallel_map(_job, jobs, workers, progress=progress)
    return sorted(rows, key=lambda r: (r["policy"], r["scenario"], r["seed"]))


_TABLE_METRICS = ("time", "collisions", "e_dist_own", "e_sim_own", "e_dist_nominal", "e_sim_nominal", "min_obstacle_clearance", "policy_ms_mean")


def aggregate(rows: list[dict[str, Any]], metrics: Iterable[str] = _TABLE_METRICS) -> list[dict[str, Any]]:
    """Per (policy, scenario): episodes, success rate with its Wilson 95 % interval, mean and
    std of each metric.  Time is averaged over successful episodes only (as the paper)."""
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault((r["policy"], r["scenario"]), []).append(r)
    out = []
    for (pol, sc), rs in sorted(groups.items()):
        n = len(rs)
        k = sum(bool(r.get("success")) for r in rs)
        lo, hi = wilson_interval(k, n)
        agg: dict[str, Any] = {"policy": pol, "scenario": sc, "episodes": n, "failed_runs": sum(not r.get("ok", True) for r in rs),
                               "success_rate": k / n if n else float("nan"), "sr_ci_low": lo, "sr_ci_high": hi}
        for m in metrics:
            src = [r for r in rs if r.get("success")] if m == "time" else rs
            vals = np.array([r[m] for r in src if isinstance(r.get(m), (int, float)) and np.isfinite(r[m])], float)
            agg[f"{m}_mean"] = float(vals.mean()) if vals.size else float("nan")
            agg[f"{m}_std"] = float(vals.std()) if vals.size else float("nan")
        out.append(agg)
    return out


def format_table(table: list[dict[str, Any]], metrics: Iterable[str] = _TABLE_METRICS) -> str:
    """A Markdown table of :func:`aggregate`'s output."""
    metrics = list(metrics)
    head = ["policy", "scenario", "n", "SR % [95 % CI]"] + metrics
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for a in table:
        cells = [a["policy"], a["scenario"], str(a["episodes"]), f"{100 * a['success_rate']:.0f} [{100 * a['sr_ci_low']:.0f}, {100 * a['sr_ci_high']:.0f}]"]
        for m in metrics:
            mu, sd = a[f"{m}_mean"], a[f"{m}_std"]
            cells.append("–" if not np.isfinite(mu) else f"{mu:.3g} ± {sd:.2g}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
