"""Trace every failed episode of the robustness sweep, and name its cause.

    python benchmarks/trace_failures.py [--out DIR] [--only GROUP] [--policy KEY] [--scenario NAME]
        [--workers K] [--limit K] [--report-only] [--doc FILE]

For each episode whose latest row in ``DIR/<group>/rows.jsonl`` (the sweep of
``benchmarks/expert_robustness.py``, default ``docs/results/robustness/sweep``) did not reach the
goal, this replays it with :func:`deform_lab.diagnose.diagnose` (same world, seed, team size and
cap, no video) and appends one JSON line to ``DIR/<group>/traces.jsonl`` as soon as it ends:

* the episode's key and the row's code version, and the tracer's own provenance (a line per
  session, as in the rows files);
* ``replay_matches``: whether the replay ended as the row did (steps, time, contacts and the
  closest pair, compared exactly).  A trace whose replay differs describes another episode, and
  the report says so;
* ``cause`` (:func:`deform_lab.diagnose.failure_cause`, by :func:`deform_lab.diagnose.trace_failure`) and the robot that decided it; the stall
  lasting to the end: its start, the team's progress in it, its formations and assignments, and
  per robot far from its slot its distance to it, clearance, distance moved, how often its
  straight line to its slot crossed a seen obstacle and its modes.

Episodes already traced for the same row (same key and row code version) are skipped, so an
interrupted run goes on where it stopped.  The report (the block ``failure-traces`` of ``--doc``,
default ``docs/results/robustness.md``) counts the causes per policy and world, with the seeds.
This is the experiments layer: the replay reads the env's ground truth (guidance path,
clearances) to describe what happened; the policies do not.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import expert_robustness as sweep  # noqa: E402  (the sweep's groups and rows files)

ROOT = Path(__file__).resolve().parents[1]
BLOCK = "failure-traces"


def traces_path(out: Path, group: sweep.Group) -> Path:
    return Path(out) / group.name / "traces.jsonl"


def failures(out: Path, group: sweep.Group, policies: set[str] | None, scenarios: set[str] | None) -> list[dict[str, Any]]:
    """The latest row of every episode of ``group`` that did not reach the goal (and ran)."""
    _, rows = sweep.read_group(out, group)
    keep = []
    for r in sweep.latest_rows(rows).values():
        if r.get("reached_goal") or not r.get("ok", True):
            continue
        if (policies and r["policy"] not in policies) or (scenarios and r["scenario"] not in scenarios):
            continue
        keep.append(r)
    return sorted(keep, key=lambda r: (r["policy"], r["scenario"], int(r["seed"])))


def _trace_key(r: dict[str, Any]) -> tuple:
    from deform_lab.evaluation import episode_key

    return (*episode_key(r), r.get("code_version"))


def run(out: Path, groups: list[sweep.Group], policies: set[str] | None, scenarios: set[str] | None, workers: int | None, limit: int | None) -> int:
    """Trace the untraced failures; returns how many were traced."""
    from deform_env.parallel import iter_parallel
    from deform_env.provenance import provenance
    from deform_lab.diagnose import trace_failure
    from deform_lab.evaluation import RowsFile

    done = 0
    for g in groups:
        store = RowsFile(traces_path(out, g))
        _, have = store.read()
        seen = {_trace_key({**t, "code_version": t.get("row_code_version")}) for t in have}
        todo = [r for r in failures(out, g, policies, scenarios) if _trace_key(r) not in seen]
        if limit is not None:
            todo = todo[: max(0, limit - done)]
        if not todo:
            continue
        print(f"{g.name}: tracing {len(todo)} failed episodes", flush=True)
        store.start_session(provenance(workers))
        for row, t in iter_parallel(trace_failure, todo, workers, progress=sys.stderr.isatty(), desc=f"traces {g.name}"):
            if isinstance(t, Exception):
                print(f"  {row['policy']} {row['scenario']} seed {row['seed']}: {type(t).__name__}: {t}", flush=True)
                continue
            store.append(t)
            done += 1
            print(f"  {t['policy']} {t['scenario']} seed {t['seed']}: {t['cause']}" + ("" if t["replay_matches"] else " (the replay differs from the row)"), flush=True)
    return done


def _seeds(seeds: list[int]) -> str:
    if len(seeds) == 1:
        return f"seed {seeds[0]}"
    return "seeds " + sweep._span(seeds)


def report(out: Path, groups: list[sweep.Group]) -> str:
    """The ``failure-traces`` block: per policy, group and world, the failures, how many are
    traced, and the causes with their seeds."""
    from deform_lab.diagnose import CAUSES
    from deform_lab.evaluation import RowsFile

    lines = []
    versions: Counter = Counter()
    totals: Counter = Counter()
    n_failures = n_differ = 0
    for g in groups:
        _, have = RowsFile(traces_path(out, g)).read()
        latest = {_trace_key({**t, "code_version": t.get("row_code_version")}): t for t in have}
        per_cell: dict[tuple, list] = defaultdict(list)
        for r in failures(out, g, None, None):
            per_cell[(r["policy"], r["scenario"])].append((r, latest.get(_trace_key(r))))
        for (policy, scenario), items in sorted(per_cell.items()):
            traced = [t for _, t in items if t is not None]
            versions.update(t["code_version"] for t in traced)
            totals.update(t["cause"] for t in traced)
            n_failures += len(items)
            n_differ += sum(not t["replay_matches"] for t in traced)
            by: dict[str, list[int]] = defaultdict(list)
            for t in traced:
                by[t["cause"]].append(int(t["seed"]))
            differ = [int(t["seed"]) for t in traced if not t["replay_matches"]]
            text = f"| `{policy}` | {scenario} | {g.num_robots} | {len(items)} | {len(traced)} | "
            text += "; ".join(f"{c} {len(s)} ({_seeds(sorted(s))})" for c, s in sorted(by.items(), key=lambda kv: (-len(kv[1]), kv[0]))) or "–"
            text += f" | {', '.join(map(str, differ)) or 'none'} |"
            lines.append(text)
    if not lines:
        return "No failed episode in the sweep's rows."
    total = sum(totals.values())
    summary = (f"Traced so far: {total} of {n_failures} failures" + (": " + "; ".join(f"{c} {k}" for c, k in totals.most_common()) if total else "")
               + f". Replays that differ from their row: {n_differ}.")
    head = ["Every episode of the sweep that did not reach the goal, replayed by `benchmarks/trace_failures.py` "
            f"(tracer code version{'s' if len(versions) > 1 else ''} {', '.join(f'`{v}`' for v in sorted(versions)) or '–'}). "
            "The cause is that of the stall lasting to the end of the episode:", ""]
    head += [f"* **{c}**: {d}." for c, d in CAUSES.items()]
    head += ["", summary, "", "| policy | world | N | failures | traced | causes | replays that differ from the row |", "|---|---|---|---|---|---|---|"]
    return "\n".join(head + lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=None, help=f"the sweep's directory (default {sweep.DEFAULT_OUT.relative_to(ROOT)})")
    ap.add_argument("--only", choices=[g.name for g in sweep.GROUPS], action="append", default=None, help="only this group (repeatable)")
    ap.add_argument("--policy", action="append", default=None, help="only this policy (repeatable)")
    ap.add_argument("--scenario", action="append", default=None, help="only this world (repeatable)")
    ap.add_argument("--workers", type=int, default=None, help="worker processes (default: every core)")
    ap.add_argument("--limit", type=int, default=None, help="trace at most K episodes in this run")
    ap.add_argument("--report-only", action="store_true", help="write the report from the traces on disk; trace nothing")
    ap.add_argument("--doc", default=None, help="Markdown file with the failure-traces markers (default docs/results/robustness.md)")
    a = ap.parse_args(argv)
    out = Path(a.out) if a.out else sweep.DEFAULT_OUT
    groups = [g for g in sweep.GROUPS if not a.only or g.name in a.only]
    if a.limit is not None and a.limit < 0:
        ap.error(f"--limit must be >= 0, got {a.limit}")
    status = 0
    if not a.report_only:
        from deform_env.parallel import interruptible

        try:
            with interruptible():
                run(out, groups, set(a.policy or ()) or None, set(a.scenario or ()) or None, a.workers, a.limit)
        except KeyboardInterrupt:
            sweep._stop_workers()
            print(f"\ninterrupted: the finished traces are in {out}/<group>/traces.jsonl; rerun to continue", file=sys.stderr, flush=True)
            status = 130
    text = report(out, list(sweep.GROUPS))
    print(text)
    if a.doc or a.out is None:
        from deform_lab.doc_blocks import write_block

        doc = Path(a.doc) if a.doc else sweep.DEFAULT_DOC
        write_block(doc, BLOCK, text)
        print(f"wrote the {BLOCK} block of {doc}", flush=True)
    return status


if __name__ == "__main__":
    sys.exit(main())
