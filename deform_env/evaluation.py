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
:func:`policies.make_policy`) or ``module:factory``.
"""

from __future__ import annotations

import os
import time
import traceback
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Iterable

import numpy as np

from .metrics import wilson_interval

__all__ = ["run_episode_row", "evaluate", "aggregate", "format_table", "process_pool"]


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A worker pool whose processes start clean (``forkserver``, else ``spawn``), never by a
    bare ``fork``: forking a process that already runs threads (torch's, tqdm's, a pool's)
    can deadlock the child."""
    import multiprocessing as mp

    method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(method))


def run_episode_row(policy: str, scenario: str, seed: int, num_robots: int = 4, max_cycles: int | None = None, record: bool = False) -> dict[str, Any]:
    """One episode -> one row (never raises: a failure is a row with ``ok=False``).

    With ``record=True`` the row also holds the demonstration: ``row["demo"] = {"obs": (T*N,
    obs_size) float32, "actions": (T*N, 2) float32, "index": (T*N,) robot index}`` — every
    robot's observation and the action the policy gave it, step by step (imitation learning).
    """
    row: dict[str, Any] = {"policy": policy, "scenario": scenario, "seed": int(seed), "num_robots": int(num_robots)}
    try:
        from deform_env import parallel_env
        from policies import make_policy

        env = parallel_env(scenario=scenario, num_robots=num_robots, max_cycles=max_cycles)
        pol = make_policy(policy)
        obs, _ = env.reset(seed=seed)
        pol.reset(env.team_spec, seed=seed)
        compute = []
        infos: dict = {}
        demo_obs, demo_act, demo_idx = [], [], []
        while env.agents:
            t0 = time.perf_counter()
            actions = pol.act(obs)
            compute.append(time.perf_counter() - t0)
            if record:
                for i, a in enumerate(env.possible_agents):
                    if a in obs and a in actions:
                        demo_obs.append(obs[a])
                        demo_act.append(np.clip(np.asarray(actions[a], np.float32), -1.0, 1.0))
                        demo_idx.append(i)
            target = pol.intended_formation() if callable(getattr(pol, "intended_formation", None)) else None
            env.set_intended_formation(None if not target else target["positions"])
            obs, _, _, _, infos = env.step(actions)
        ep = next(iter(infos.values()))["episode"]
        row.update({k: v for k, v in ep.items() if not isinstance(v, list)})
        row["formations"] = "->".join(pol.formation_history() if callable(getattr(pol, "formation_history", None)) else ep["formations"])
        row["oracle_formations"] = "->".join(ep["oracle_formations"])
        row["policy_ms_mean"] = 1000.0 * float(np.mean(compute))
        row["policy_ms_p95"] = 1000.0 * float(np.percentile(compute, 95))
        row["ok"], row["error"] = True, ""
        if record:
            row["demo"] = {"obs": np.asarray(demo_obs, np.float32), "actions": np.asarray(demo_act, np.float32), "index": np.asarray(demo_idx, np.int16)}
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
    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs) or 1))
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        tqdm = None
    bar = tqdm(total=len(jobs), desc="episodes", disable=not progress or tqdm is None) if tqdm else None
    rows = []
    if workers == 1:
        for j in jobs:
            rows.append(_job(j))
            if bar:
                bar.update()
    else:
        with process_pool(workers) as pool:
            for r in pool.map(_job, jobs):
                rows.append(r)
                if bar:
                    bar.update()
    if bar:
        bar.close()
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
