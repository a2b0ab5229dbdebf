"""Learned policies against the DEFORM expert (issue 13): the shipped models ``pretrained:corridor``
and ``pretrained:general`` (each the mean of several fits), with and without the safety filter, on
the evaluation seeds, with the first member of each (``corridor-1``, ``general-1``: the single
model each was before) beside them, and the generated tables of ``docs/results/learning.md``.

    python benchmarks/learning.py [--stage eval|report|all] [--episodes 20] [--workers 1]
        [--rows docs/results/learning/rows.jsonl] [--doc docs/results/learning.md] [--policy KEY ...]

* ``eval``: every (policy, scenario) of :data:`PLAN` on seeds 900 .. 900 + episodes - 1 (the
  evaluation seeds: no training or labelling episode uses 900-999, :mod:`deform_train.seeds`),
  4 robots, through :func:`deform_lab.evaluation.evaluate` into ``ROWS`` (JSON lines, one row
  per finished episode, stamped with the code version; a rerun runs only the episodes missing
  for the running code version, so a new model — a new commit — is evaluated again).  The
  expert runs :data:`SPEED_EPISODES` of the corridor seeds in the same run, as the reference for
  the compute per step.
* ``speed``: the compute per team step of the expert and of every learned policy, with and
  without the filter, measured in one process, in turns (:data:`SPEED_POLICIES`, 300 steps of
  corridor seed 900 each, 3 turns): wall time and this process's CPU time per ``act`` call,
  mean, median and 95th percentile (on a machine shared with other jobs the wall time includes
  waiting for a core; the CPU time does not), into ``SPEED`` (JSON, stamped with the code
  version).
* ``report``: the block ``learning-results`` of ``DOC`` (between its markers,
  :mod:`deform_lab.doc_blocks`) from ``ROWS`` and the shipped models' ``.json`` sidecars (how
  each was trained, on what data, for how long).

Training is not redone here: each model's sidecar (``policies/pretrained/NAME.json``) holds the
``deform train dagger`` commands that made it (an ensemble's lists its members, each with its own).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EVAL_SEED = 900
#: (policy, scenarios) evaluated on the evaluation seeds
PLAN: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("safe:pretrained:corridor", ("corridor", "random_corridor")),
    ("pretrained:corridor", ("corridor", "random_corridor")),
    ("safe:pretrained:general", ("obstacle_rich", "random_forest", "random_maze")),
    ("pretrained:general", ("obstacle_rich", "random_forest", "random_maze")),
    # one member alone: what averaging the fits changes
    ("safe:pretrained:corridor-1", ("corridor", "random_corridor")),
    ("pretrained:corridor-1", ("corridor", "random_corridor")),
    ("safe:pretrained:general-1", ("obstacle_rich", "random_forest", "random_maze")),
    ("pretrained:general-1", ("obstacle_rich", "random_forest", "random_maze")),
)
#: expert episodes (corridor, the first evaluation seeds) measured in the same run for the compute per step
SPEED_EPISODES = 3
MODELS = ("corridor", "general")
SPEED_POLICIES = ("deform", "safe:pretrained:corridor", "pretrained:corridor", "safe:pretrained:general", "pretrained:general")
SPEED_STEPS, SPEED_TURNS = 300, 3


def measure_speed(path: Path, steps: int = SPEED_STEPS, turns: int = SPEED_TURNS) -> dict:
    """Per policy of :data:`SPEED_POLICIES`: mean wall and CPU ms per ``act`` over ``turns`` runs of
    ``steps`` steps of corridor seed 900 (each policy drives its own episode); writes ``path``."""
    import time

    import deform_env
    from deform_env.provenance import provenance
    from deform_env.registry import make_policy

    wall: dict[str, list[float]] = {p: [] for p in SPEED_POLICIES}
    cpu: dict[str, list[float]] = {p: [] for p in SPEED_POLICIES}
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None  # what else ran on the machine, for the report
    for _ in range(turns):
        for key in SPEED_POLICIES:
            env = deform_env.parallel_env(scenario="corridor")
            obs, _ = env.reset(seed=EVAL_SEED)
            pol = make_policy(key)
            pol.reset(env.team_spec, seed=EVAL_SEED)
            for _k in range(steps):
                t0, c0 = time.perf_counter(), time.process_time()
                act = pol.act(obs)
                wall[key].append(time.perf_counter() - t0)
                cpu[key].append(time.process_time() - c0)
                obs, _, term, trunc, _ = env.step(act)
                if all(term.values()) or all(trunc.values()):
                    break
    def stats(xs: list[float], what: str) -> dict[str, float]:
        ms = 1e3 * np.asarray(xs)
        return {f"{what}_ms": float(np.mean(ms)), f"{what}_ms_median": float(np.median(ms)), f"{what}_ms_p95": float(np.percentile(ms, 95))}

    out = {"provenance": provenance(1), "scenario": "corridor", "seed": EVAL_SEED, "steps": steps, "turns": turns, "load_at_start": load,
           "policies": {p: {**stats(wall[p], "wall"), **stats(cpu[p], "cpu"), "calls": len(wall[p])} for p in SPEED_POLICIES}}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1))
    return out


def evaluate_plan(rows: Path, episodes: int, workers: int | None, only: list[str] | None = None) -> list[dict]:
    """Run what :data:`PLAN` lacks in ``rows`` (resumable; ``only``: these policies of it, and
    the expert's speed episodes only when ``"deform"`` is named); returns the rows it ran or kept."""
    from deform_lab.evaluation import evaluate

    seeds = range(EVAL_SEED, EVAL_SEED + episodes)
    out: list[dict] = []
    for pol, scenarios in PLAN:
        if only and pol not in only:
            continue
        out += evaluate([pol], list(scenarios), seeds, workers=workers, rows_file=rows, resume=True, progress=False)
        print(f"eval {pol} done", flush=True)
    if only and "deform" not in only:
        return out
    out += evaluate(["deform"], ["corridor"], range(EVAL_SEED, EVAL_SEED + SPEED_EPISODES), workers=workers, rows_file=rows, resume=True, progress=False)
    return out


def _current_rows(rows: Path) -> list[dict]:
    """The last row of each episode in ``rows``, of the newest code version that made any."""
    from deform_lab.evaluation import RowsFile, episode_key

    _, all_rows = RowsFile(rows).read()
    last: dict[tuple, dict] = {}
    for r in all_rows:
        last[episode_key(r)] = r
    return list(last.values())


def _count(k: int, n: int) -> str:
    return f"{k} of {n}"


def results_table(rows: list[dict]) -> str:
    """One line per (policy, scenario): success, no-contact and goal counts, contacts per
    episode (robot-robot / robot-obstacle), mean policy time per team step, code versions."""
    from deform_lab.evaluation import aggregate

    lines = ["| policy | scenario | success | no contact | every robot at the goal | contacts per episode, r-r / r-o | policy time per team step | code version |",
             "|---|---|---|---|---|---|---|---|"]
    order = {p: i for i, (p, _) in enumerate(PLAN)}
    for a in sorted(aggregate(rows), key=lambda a: (order.get(a["policy"], 99), a["scenario"])):
        rs = [r for r in rows if r["policy"] == a["policy"] and r["scenario"] == a["scenario"]]
        n = len(rs)
        succ = sum(bool(r.get("success")) for r in rs)
        safe = sum((r.get("collisions") or 0) == 0 and r.get("ok", True) for r in rs)
        goal = sum(bool(r.get("reached_goal")) for r in rs)
        versions = ", ".join(sorted({str(r.get("code_version")) for r in rs}))
        seeds = sorted(int(r["seed"]) for r in rs)
        lines.append(f"| `{a['policy']}` | {a['scenario']} (seeds {seeds[0]}–{seeds[-1]}) | {_count(succ, n)} | {_count(safe, n)} | {_count(goal, n)} | "
                     f"{a['robot_robot_mean']:.2g} / {a['robot_obstacle_mean']:.2g} | {a['policy_ms_mean_mean']:.2f} ms | `{versions}` |")
    return "\n".join(lines)


def speed_table(path: Path) -> str:
    """The ``speed`` stage's measurement as a table (ms per team step: median and p95 over every
    ``act`` call, and the expert's multiple of the medians)."""
    if not path.exists():
        return "(no speed measurement yet: `--stage speed`)"
    m = json.loads(path.read_text())
    pol = m["policies"]
    ex = pol["deform"]
    lines = [f"Compute per team step, measured in one process in turns (`--stage speed`: {m['turns']} x {m['steps']} steps of corridor seed {m['seed']} per policy, "
             f"code version `{m['provenance']['code_version']}`, {m['provenance']['cpu']}, {m['provenance']['cores']} cores"
             + (f", 1-minute load average {m['load_at_start']:.1f} at its start" if m.get("load_at_start") is not None else "") + "); "
             "median and 95th percentile over the calls, and the expert's median over the policy's:", "",
             "| policy | CPU time per step, median | p95 | expert / this (CPU medians) | wall time per step, median | p95 | expert / this (wall medians) |",
             "|---|---|---|---|---|---|---|"]
    for k, v in pol.items():
        lines.append(f"| `{k}` | {v['cpu_ms_median']:.2f} ms | {v['cpu_ms_p95']:.2f} ms | {ex['cpu_ms_median'] / v['cpu_ms_median']:.1f}x | "
                     f"{v['wall_ms_median']:.2f} ms | {v['wall_ms_p95']:.2f} ms | {ex['wall_ms_median'] / v['wall_ms_median']:.1f}x |")
    return "\n".join(lines)


def speed_line(rows: list[dict]) -> str:
    """The learned policies' and the expert's mean policy time per team step on the same corridor seeds."""
    seeds = {EVAL_SEED + k for k in range(SPEED_EPISODES)}
    per: dict[str, list[float]] = {}
    for r in rows:
        if r["scenario"] == "corridor" and int(r["seed"]) in seeds and isinstance(r.get("policy_ms_mean"), (int, float)):
            per.setdefault(r["policy"], []).append(float(r["policy_ms_mean"]))
    if "deform" not in per:
        return "(the expert's speed rows are missing)"
    ex = float(np.mean(per["deform"]))
    parts = [f"`{p}` {np.mean(v):.2f} ms ({ex / np.mean(v):.0f}x faster)" for p, v in sorted(per.items()) if p != "deform"]
    return (f"Wall time of the policy per team step in the evaluation episodes above, corridor seeds {min(seeds)}–{max(seeds)}: the expert (`deform`) {ex:.1f} ms; "
            + "; ".join(parts) + ".")


def cost_table() -> str:
    """Each shipped model: algorithm, network, data, samples, wall time (from its sidecar)."""
    from deform_policies.learned import PRETRAINED_DIR

    lines = ["| model | algorithm | network | training data | samples (robot-steps) | wall time | within 2 h on 2 cores |", "|---|---|---|---|---|---|---|"]
    for m in MODELS:
        side = PRETRAINED_DIR / f"{m}.json"
        if not side.exists():
            continue
        info = json.loads(side.read_text())
        wall = float(info.get("wall_s_total", info.get("wall_s", float("nan"))))
        lines.append(f"| `pretrained:{m}` | {info.get('algo')} | {info.get('net', 'mlp')} | {info.get('data_summary', '')} | {info.get('samples')} | "
                     f"{wall / 60:.0f} min | {'yes' if wall <= 7200 else 'no'} |")
    return "\n".join(lines)


#: the learning issue's acceptance: (policy, scenario, least success share); success includes "no contact"
ACCEPT = (
    ("safe:pretrained:corridor", "corridor", 0.9), ("safe:pretrained:corridor", "random_corridor", 0.9),
    ("pretrained:corridor", "corridor", 0.7), ("pretrained:corridor", "random_corridor", 0.7),
    ("safe:pretrained:general", "obstacle_rich", 0.7), ("safe:pretrained:general", "random_forest", 0.8),
    ("safe:pretrained:general", "random_maze", 0.8),
)
#: a learned policy with the filter: at most this much compute per team step (ms), and this many times less than the expert
ACCEPT_MS, ACCEPT_FACTOR = 2.0, 10.0


def acceptance(rows: list[dict], speed: Path) -> str:
    """The ``learning-acceptance`` block: each acceptance line of the learning issue, met or
    not, from the rows (a success reaches the goal without a contact) and the speed measurement
    (CPU time per step).  ``safe:pretrained:corridor`` must also have no contact in any episode."""
    lines = []
    for pol, sc, share in ACCEPT:
        rs = [r for r in rows if r["policy"] == pol and r["scenario"] == sc]
        strict = pol == "safe:pretrained:corridor"
        want = f"at least {100 * share:.0f} % success" + (" and zero contacts" if strict else "")
        if not rs:
            lines.append(f"* `{pol}` on {sc}, {want}: no rows yet.")
            continue
        k = sum(bool(r.get("success")) for r in rs)
        hits = sum((r.get("collisions") or 0) > 0 for r in rs)
        met = k >= share * len(rs) - 1e-9 and (hits == 0 or not strict)
        lines.append(f"* `{pol}` on {sc}, {want}: {_count(k, len(rs))} successes, {hits} episodes with a contact: " + ("**met**." if met else "not met."))
    if speed.exists():
        pol = json.loads(speed.read_text())["policies"]
        ex = pol["deform"]["cpu_ms_median"]
        for p, v in pol.items():
            if p.startswith("safe:"):
                ok = v["cpu_ms_median"] <= ACCEPT_MS and ex / v["cpu_ms_median"] >= ACCEPT_FACTOR
                lines.append(f"* `{p}`, at most {ACCEPT_MS:g} ms per team step and {ACCEPT_FACTOR:g}x less than the expert (median CPU time, "
                             f"the speed measurement): {v['cpu_ms_median']:.2f} ms, {ex / v['cpu_ms_median']:.1f}x: " + ("**met**." if ok else "not met."))
    return "\n".join(lines)


def _machines(rows_path: Path, rows: list[dict]) -> str:
    """Where ``rows`` were made, from the provenance lines of their code versions in ``rows_path``:
    CPU, cores and worker processes of each session."""
    from deform_lab.evaluation import RowsFile

    versions = {r.get("code_version") for r in rows}
    seen: list[str] = []
    for prov, _ in RowsFile(rows_path).sessions():
        if prov.get("code_version") in versions:
            w = prov.get("workers", "?")
            what = f"{prov.get('cpu', '?')}, {prov.get('cores', '?')} cores, {w} worker process{'' if w == 1 else 'es'}"
            if what not in seen:
                seen.append(what)
    return "; ".join(seen) or "machine not recorded"


def report(rows_path: Path, doc: Path, speed: Path | None = None) -> str:
    from deform_lab.doc_blocks import markers, write_block

    rows = _current_rows(rows_path)
    rel = os.path.relpath(rows_path, doc.parent)
    text = "\n\n".join([
        f"Rows: [`{rel}`]({rel}) ({len(rows)} episodes, 4 robots; {_machines(rows_path, rows)}). "
        "Success = every robot at the goal within the time limit and no contact.",
        results_table(rows),
        speed_line(rows),
        speed_table(speed if speed is not None else rows_path.with_name("speed.json")),
        "Training cost (from the models' sidecars, `policies/pretrained/*.json`):",
        cost_table(),
    ])
    write_block(doc, "learning-results", text)
    if markers("learning-acceptance")[0] in doc.read_text():
        write_block(doc, "learning-acceptance", acceptance(rows, speed if speed is not None else rows_path.with_name("speed.json")))
    return text


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--stage", default="all", choices=["all", "eval", "speed", "report"])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--policy", action="append", default=None, help="eval: only these policies of the plan (repeatable; deform: the speed episodes)")
    p.add_argument("--rows", default=str(ROOT / "docs/results/learning/rows.jsonl"))
    p.add_argument("--doc", default=str(ROOT / "docs/results/learning.md"))
    a = p.parse_args()
    if a.stage in ("all", "eval"):
        evaluate_plan(Path(a.rows), a.episodes, a.workers, a.policy)
    if a.stage in ("all", "speed"):
        measure_speed(Path(a.rows).with_name("speed.json"))
    if a.stage in ("all", "report"):
        print(report(Path(a.rows), Path(a.doc)))


if __name__ == "__main__":
    main()
