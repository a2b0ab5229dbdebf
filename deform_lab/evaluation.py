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

**Sweeps never lose finished work.**  With ``rows_file`` (``deform eval --out DIR`` writes
``DIR/rows.jsonl``) every finished episode is appended at once as one JSON line, flushed to
disk; the file's first line is the :func:`~deform_env.provenance.provenance` record, and a
resumed run that adds rows appends its own before them (CPU, workers, date of each session).  Every
row carries the ``code_version``, ``row_schema`` and ``numerics`` it was made with (:func:`~deform_env.provenance.row_stamp`).  ``resume=True`` runs
only the episodes the file does not hold yet, reusing rows of the same code version and
schema only (``allow_stale=True`` also reuses others, marked ``stale``).  Ctrl-C stops the
workers at once; a killed run leaves every finished row on disk.
"""

from __future__ import annotations

import json
import os
import traceback
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from deform_env import parallel_env
from deform_env.metrics import wilson_interval
from deform_env.parallel import WorkerLost, default_workers, iter_parallel, process_pool
from deform_env.provenance import is_current, provenance, row_stamp
from deform_env.registry import make_policy
from deform_env.rollout import RecordTeam, rollout

__all__ = ["run_episode_row", "evaluate", "aggregate", "format_table", "process_pool", "RowsFile", "episode_key", "json_safe"]


def episode_key(row: dict[str, Any]) -> tuple:
    """What identifies an episode: policy, scenario, seed, team size and episode cap."""
    return (row["policy"], row["scenario"], int(row["seed"]), int(row["num_robots"]), row.get("max_cycles"))


class RowsFile:
    """Finished episodes, one JSON line each, appended and flushed as they finish.

    The first line is ``{"provenance": ...}``.  A torn last line (a run killed while writing)
    is skipped when reading.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def read(self) -> tuple[dict | None, list[dict[str, Any]]]:
        """``(provenance, rows)`` of the file (``(None, [])`` if there is none)."""
        if not self.path.exists():
            return None, []
        prov, rows = None, []
        for line in self.path.read_text().splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if "provenance" in rec and len(rec) == 1:
                prov = prov or rec["provenance"]
            else:
                rows.append(rec)
        return prov, rows

    def sessions(self) -> list[tuple[dict, list[dict[str, Any]]]]:
        """Each session's provenance record with the rows that follow it, in file order (rows
        before any provenance line are left out; ``[]`` if there is no file)."""
        if not self.path.exists():
            return []
        out: list[tuple[dict, list[dict[str, Any]]]] = []
        for line in self.path.read_text().splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if not isinstance(rec, dict):
                continue
            if len(rec) == 1 and isinstance(rec.get("provenance"), dict):
                out.append((rec["provenance"], []))
            elif out:
                out[-1][1].append(rec)
        return out

    def start(self, record: dict) -> None:
        """Create the file with its provenance line if it does not exist yet."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if not self.path.exists() or self.path.stat().st_size == 0:
            self._write({"provenance": record})

    def start_session(self, record: dict) -> None:
        """Append a provenance line for the rows that follow (one per session that runs into
        the file; a new file starts with it)."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._write({"provenance": record})

    def append(self, row: dict[str, Any]) -> None:
        self._write({k: v for k, v in row.items() if k != "demo"})

    def _write(self, rec: dict) -> None:
        line = json.dumps(json_safe(rec), default=str) + "\n"
        with open(self.path, "a") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())


def json_safe(x: Any) -> Any:
    """``x`` with every non-finite float (nan, inf) replaced by None, through dicts and lists."""
    if isinstance(x, float) and not np.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, list):
        return [json_safe(v) for v in x]
    return x


def run_episode_row(policy: str, scenario: str, seed: int, num_robots: int = 4, max_cycles: int | None = None, record: bool = False) -> dict[str, Any]:
    """One episode -> one row (never raises: a failure is a row with ``ok=False``).

    With ``record=True`` the row also holds the demonstration: ``row["demo"] = {"obs": (T*N,
    obs_size) float32, "actions": (T*N, 2) float32, "index": (T*N,) robot index}`` — every
    robot's observation and the action the policy gave it, step by step (imitation learning).
    """
    row: dict[str, Any] = {"policy": policy, "scenario": scenario, "seed": int(seed), "num_robots": int(num_robots), "max_cycles": max_cycles,
                           **row_stamp()}
    try:
        env = parallel_env(scenario=scenario, num_robots=num_robots, max_cycles=max_cycles)
        rec = RecordTeam() if record else None
        pol = make_policy(policy)
        ep = rollout(env, pol, seed, hooks=[rec] if rec else [])
        row.update({k: v for k, v in ep.metrics.items() if not isinstance(v, list)})
        for k, v in (getattr(pol, "diagnostics", None) or {}).items():  # the policy's own counters (the expert's recovery entries, ...)
            row.setdefault(k, v)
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


def _check_names(policies: list[str], scenarios: list[str]) -> None:
    """Raise before any episode runs (ValueError naming it) for a scenario or a policy that
    cannot be made: a misspelt name would otherwise fail every episode, one row at a time."""
    from deform_env.scenarios import ScenarioSource

    for s in dict.fromkeys(scenarios):
        ScenarioSource.resolve(s)  # ScenarioError (a ValueError) naming it and the known ones
    for p in dict.fromkeys(policies):
        make_policy(p)


def evaluate(
    policies: Iterable[str],
    scenarios: Iterable[str],
    seeds: Iterable[int],
    num_robots: int = 4,
    workers: int | None = None,
    max_cycles: int | None = None,
    progress: bool = True,
    record: bool = False,
    rows_file: str | Path | None = None,
    resume: bool = False,
    allow_stale: bool = False,
    backend: str = "local",
    ray_address: str | None = None,
    session: bool = True,
) -> list[dict[str, Any]]:
    """Every (policy, scenario, seed) episode; rows sorted by (policy, scenario, seed).

    Args:
        workers: processes (default: ``os.cpu_count()``); 1 runs in this process.  With
            ``backend="ray"``: the CPUs of a local Ray (None: all cores).
        record: keep each episode's observations and actions in ``row["demo"]`` (see
            :func:`run_episode_row`; not written to ``rows_file``).
        rows_file: append every finished row to this JSON-lines file (see the module docstring).
        resume: run only the episodes ``rows_file`` does not hold yet (of this code version;
            of an episode written more than once, the last row counts).
        allow_stale: with ``resume``, also reuse rows of another code version or schema
            (marked ``stale``) for the episodes that have no row of this version.
        backend: ``"local"`` (a process pool on this machine) or ``"ray"`` (one Ray task per
            episode, :mod:`deform_lab.ray_backend`; the same rows).
        ray_address: with ``backend="ray"``: None starts a local Ray, ``"auto"`` joins this
            machine's cluster, ``"ray://HOST:PORT"`` connects to a remote one.
        session: when there are episodes to run into an existing ``rows_file``, append a
            provenance line for them first; False for a caller that writes its own line once
            for several calls (the Table III sweep, the robustness sweep).

    Raises:
        ValueError: ``rows_file`` already holds rows and ``resume`` is not set, or an unknown
            ``backend``.
    """
    if backend not in ("local", "ray"):
        raise ValueError(f"backend must be 'local' or 'ray', got {backend!r}")
    policies, scenarios = list(policies), list(scenarios)
    _check_names(policies, scenarios)
    jobs = [(p, s, int(k), num_robots, max_cycles, record) for p in policies for s in scenarios for k in seeds]
    store = RowsFile(rows_file) if rows_file is not None else None
    kept: list[dict[str, Any]] = []
    if store is not None:
        _, old = store.read()
        if old and not resume:
            raise ValueError(f"{store.path} already holds {len(old)} rows: resume them (--resume) or remove the file")
        wanted = {episode_key({"policy": p, "scenario": s, "seed": k, "num_robots": n, "max_cycles": m}) for p, s, k, n, m, _ in jobs}
        current: dict[tuple, dict[str, Any]] = {}  # per episode: its last row of this code version and schema
        other: dict[tuple, dict[str, Any]] = {}  # and its last row of another
        for r in old:
            k = episode_key(r)
            if k not in wanted or (not r.get("ok", True) and str(r.get("error", "")).startswith("WorkerLost")):
                continue
            if is_current(r):
                current[k] = {key: v for key, v in r.items() if key != "stale"}
            else:
                other[k] = {**r, "stale": True}
        latest = {**other, **current} if allow_stale else current  # one row per episode, of this version where there is one
        kept = list(latest.values())
        done = set(latest)
        jobs = [j for j in jobs if episode_key({"policy": j[0], "scenario": j[1], "seed": j[2], "num_robots": j[3], "max_cycles": j[4]}) not in done]
        prov = {**provenance(default_workers(len(jobs), workers)), "backend": backend if backend == "local" or ray_address is None else f"ray {ray_address}"}
        # every session that adds rows says where and how they were made (CPU, workers, date)
        (store.start_session if jobs and session else store.start)(prov)
    rows = list(kept)
    if backend == "ray":
        from .ray_backend import iter_ray

        results = iter_ray(_job, jobs, address=ray_address, num_cpus=workers, progress=progress)
    else:
        results = iter_parallel(_job, jobs, workers, progress=progress)
    for job, r in results:
        if isinstance(r, WorkerLost):
            p, sc, k, n, m, _ = job
            r = {"policy": p, "scenario": sc, "seed": k, "num_robots": n, "max_cycles": m, **row_stamp(),
                 "ok": False, "success": False, "error": f"WorkerLost: {r}"}
        rows.append(r)
        if store is not None:
            store.append(r)
    return sorted(rows, key=lambda r: (r["policy"], r["scenario"], r["seed"]))


_TABLE_METRICS = ("time", "collisions", "e_dist_own", "e_sim_own", "e_dist_nominal", "e_sim_nominal", "min_obstacle_clearance", "policy_ms_mean")


def aggregate(rows: list[dict[str, Any]], metrics: Iterable[str] = _TABLE_METRICS) -> list[dict[str, Any]]:
    """Per (policy, scenario): episodes, success rate with its Wilson 95 % interval, mean and
    std of each metric.  Time is averaged over successful episodes only (as the paper).

    Also the rates the safe-learning literature reports apart (e.g. GCBF+): ``safety_rate``
    (episodes without a contact), ``goal_rate`` (episodes in which every robot reached the
    goal, contacts or not) and ``success_rate`` (both, within the time limit), each with
    its Wilson interval (``*_ci_low``, ``*_ci_high``), and the mean contacts per episode split
    into ``robot_robot_mean`` and ``robot_obstacle_mean`` (events)."""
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
        for name, ok in (("safety", lambda r: r.get("ok", True) and (r.get("collisions") or 0) == 0), ("goal", lambda r: bool(r.get("reached_goal")))):
            kk = sum(bool(ok(r)) for r in rs)
            lo_k, hi_k = wilson_interval(kk, n)
            agg.update({f"{name}_rate": kk / n if n else float("nan"), f"{name}_ci_low": lo_k, f"{name}_ci_high": hi_k})
        for key, col in (("robot_robot_collisions", "robot_robot_mean"), ("robot_obstacle_collisions", "robot_obstacle_mean")):
            vals = [r[key] for r in rs if isinstance(r.get(key), (int, float))]
            agg[col] = float(np.mean(vals)) if vals else float("nan")
        for m in metrics:
            src = [r for r in rs if r.get("success")] if m == "time" else rs
            vals = np.array([r[m] for r in src if isinstance(r.get(m), (int, float)) and np.isfinite(r[m])], float)
            agg[f"{m}_mean"] = float(vals.mean()) if vals.size else float("nan")
            agg[f"{m}_std"] = float(vals.std()) if vals.size else float("nan")
        out.append(agg)
    return out


def format_table(table: list[dict[str, Any]], metrics: Iterable[str] = _TABLE_METRICS) -> str:
    """A Markdown table of :func:`aggregate`'s output: success, safety and goal-reaching rates
    (%, with their Wilson 95 % intervals), contacts per episode split robot-robot /
    robot-obstacle, then ``metrics`` (mean ± std)."""
    metrics = list(metrics)
    head = ["policy", "scenario", "n", "SR % [95 % CI]", "safe % [CI]", "goal % [CI]", "contacts r-r / r-o"] + metrics
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def rate(a: dict, name: str, lo: str, hi: str) -> str:
        return f"{100 * a[name]:.0f} [{100 * a[lo]:.0f}, {100 * a[hi]:.0f}]"

    for a in table:
        cells = [a["policy"], a["scenario"], str(a["episodes"]), rate(a, "success_rate", "sr_ci_low", "sr_ci_high"),
                 rate(a, "safety_rate", "safety_ci_low", "safety_ci_high"), rate(a, "goal_rate", "goal_ci_low", "goal_ci_high"),
                 f"{a['robot_robot_mean']:.2g} / {a['robot_obstacle_mean']:.2g}"]
        for m in metrics:
            mu, sd = a[f"{m}_mean"], a[f"{m}_std"]
            cells.append("–" if not np.isfinite(mu) else f"{mu:.3g} ± {sd:.2g}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
