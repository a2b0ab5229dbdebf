"""The DEFORM expert's robustness sweep: success, safety and compute over worlds, seeds and team
sizes, resumable, and its section of ``docs/results/robustness.md``.

Usage::

    python benchmarks/expert_robustness.py [--out DIR] [--reuse [--allow-stale]] [--only GROUP]
        [--policy KEY] [--scenario NAME] [--workers W] [--chunk-minutes M] [--report-only]
        [--doc PATH] [--seeds K] [--max-cycles C] [--batch B]
    nohup .venv/bin/python benchmarks/expert_robustness.py --reuse --chunk-minutes 60 &

The plan: the policies ``deform`` (the paper profile, with our robustness switches: the default)
and ``deform-released`` (the released-code profile); ``--policy deform-literal`` adds the
paper's method as written (``DeformConfig.paper_literal()``) to what runs and is reported. On

* ``paper_worlds``: ``corridor``, ``obstacle_rich``, ``narrowing``, ``maze`` at N = 4, seeds 0-19;
* ``generated``: ``random_corridor``, ``random_forest``, ``random_maze``, ``random_funnel`` at
  N = 4, seeds 0-49 (a family this code version does not know is skipped, with a note);
* ``twelve_robots``: ``narrowing`` and ``corridor`` at N = 12, seeds 0-9.

Every episode runs through :func:`deform_lab.evaluation.evaluate`, which appends each finished
episode to ``DIR/<group>/rows.jsonl`` at once, so the groups resume independently; each
session that runs episodes into a file first appends its provenance line (code version,
machine, workers, date).  ``--reuse`` runs only the episodes a file does not hold for the running code
version (rows of another version are not reused, their episodes run again, unless
``--allow-stale``).  The work goes in batches of ``--batch`` episodes of one policy and one world
(default 4 x workers); ``--chunk-minutes M`` starts no batch that would end after about M
minutes, so a long sweep can run in chunks across sessions.  Ctrl-C (or SIGTERM) stops the
workers at once; finished episodes stay on disk.

After running (or with ``--report-only``, without running anything) the script rebuilds the
report from the rows on disk, prints it, and writes it between ``<!-- sweep:begin -->`` and
``<!-- sweep:end -->`` of ``--doc`` (appending the markers if the file lacks them).  ``--doc``
defaults to ``docs/results/robustness.md`` when ``--out`` is the default and to
``DIR/robustness.md`` otherwise, so a smoke test never touches the committed document.  The
report always covers the whole plan (``--only``/``--policy``/``--scenario`` select what runs,
not what is reported); ``--seeds K`` (seeds 0..K-1 in every group) and ``--max-cycles C`` change
the plan itself and are meant for smoke tests.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "docs" / "results" / "robustness" / "sweep"
DEFAULT_DOC = ROOT / "docs" / "results" / "robustness.md"
BEGIN, END = "<!-- sweep:begin -->", "<!-- sweep:end -->"
#: in the order they run: every batch of the first before any of the second
POLICIES = {"deform": "the paper profile, the default", "deform-released": "released-code profile", "deform-literal": "the paper's method as written"}
#: the profiles the plan runs unless ``--policy`` names others (the robustness issue asks for these two)
PLANNED = ("deform", "deform-released")


@dataclass(frozen=True)
class Group:
    """One part of the sweep: worlds x seeds 0..seeds-1 at one team size; one rows file."""

    name: str
    title: str
    scenarios: tuple[str, ...]
    seeds: int
    num_robots: int


GROUPS = (
    Group("paper_worlds", "the paper's worlds", ("corridor", "obstacle_rich", "narrowing", "maze"), 20, 4),
    Group("generated", "generated families", ("random_corridor", "random_forest", "random_maze", "random_funnel"), 50, 4),
    Group("twelve_robots", "twelve robots", ("narrowing", "corridor"), 10, 12),
)


def wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval ``(low, high)`` of a success rate of ``k`` successes in ``n`` trials.

    ``z`` is the normal quantile (95 % by default): with ``p = k / n`` the interval is
    ``(p + z^2 / 2n -/+ z sqrt(p (1 - p) / n + z^2 / 4n^2)) / (1 + z^2 / n)``, clipped to [0, 1].
    Unlike the normal approximation it stays inside [0, 1] and is not empty at ``k = 0`` or
    ``k = n``.  ``(nan, nan)`` when ``n = 0``.  Example: ``wilson(18, 20)`` is about
    ``(0.699, 0.972)``.  The same formula as :func:`deform_env.metrics.wilson_interval`, which
    ``deform eval``'s tables use, so the two always agree.
    """
    from deform_env.metrics import wilson_interval

    return wilson_interval(int(k), int(n), z)


# ------------------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class Cell:
    """One (group, policy, world) of the plan and its seeds."""

    group: Group
    policy: str
    scenario: str
    seeds: tuple[int, ...]
    max_cycles: int | None

    def key(self, seed: int) -> tuple:
        """The :func:`deform_lab.evaluation.episode_key` of one of its episodes."""
        return (self.policy, self.scenario, int(seed), self.group.num_robots, self.max_cycles)


def plan(seeds: int | None = None, max_cycles: int | None = None, policies: Iterable[str] = PLANNED) -> list[Cell]:
    """Every cell of the sweep for ``policies`` (keys of :data:`POLICIES`, in its order; ``seeds``:
    seeds 0..seeds-1 in every group instead of the plan's)."""
    chosen = set(policies)
    return [Cell(g, p, s, tuple(range(seeds if seeds is not None else g.seeds)), max_cycles)
            for g in GROUPS for s in g.scenarios for p in POLICIES if p in chosen]


def rows_path(out: Path, group: Group) -> Path:
    return Path(out) / group.name / "rows.jsonl"


def read_group(out: Path, group: Group) -> tuple[dict | None, list[dict[str, Any]]]:
    from deform_lab.evaluation import RowsFile

    return RowsFile(rows_path(out, group)).read()


def sessions(out: Path, group: Group) -> list[dict[str, Any]]:
    """Every provenance record of the group's rows file, one per session that ran episodes into
    it (:class:`~deform_lab.evaluation.RowsFile` reads the first only)."""
    import json

    path = rows_path(out, group)
    if not path.exists():
        return []
    out_: list[dict[str, Any]] = []
    for line in path.read_text().splitlines():
        if not line.startswith('{"provenance"'):
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if len(rec) == 1 and isinstance(rec["provenance"], dict):
            out_.append(rec["provenance"])
    return out_


def start_session(out: Path, group: Group, workers: int) -> None:
    """Append this session's provenance line (the code version, machine and workers of the rows
    that follow) to the group's rows file; a new file starts with it, as ``evaluate`` would."""
    import json

    from deform_env.provenance import provenance
    from deform_lab.evaluation import json_safe

    path = rows_path(out, group)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        f.write(json.dumps(json_safe({"provenance": provenance(workers)}), default=str) + "\n")
        f.flush()
        os.fsync(f.fileno())


def reusable(row: dict[str, Any], allow_stale: bool) -> bool:
    """Whether ``evaluate(..., resume=True)`` reuses this row instead of running its episode again
    (for planning the batches only: ``evaluate`` decides)."""
    from deform_env.provenance import ROW_SCHEMA, code_version

    if not row.get("ok", True) and str(row.get("error", "")).startswith("WorkerLost"):
        return False
    return allow_stale or (row.get("code_version") == code_version() and row.get("row_schema") == ROW_SCHEMA)


def latest_rows(rows: Iterable[dict[str, Any]]) -> dict[tuple, dict[str, Any]]:
    """The last row written for each episode (the file is append-only: a rerun comes later)."""
    from deform_lab.evaluation import episode_key

    out: dict[tuple, dict[str, Any]] = {}
    for r in rows:
        try:
            out[episode_key(r)] = r
        except (KeyError, TypeError, ValueError):
            continue
    return out


def known_scenarios() -> set[str]:
    from deform_env.scenarios import SCENARIO_NAMES

    return set(SCENARIO_NAMES)


# ------------------------------------------------------------------------------------- sweep
def _span(seeds: list[int]) -> str:
    return f"{seeds[0]}-{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1)) else ", ".join(map(str, seeds))


class Refused(Exception):
    """The sweep would mix into rows files that already hold rows (without ``--reuse``)."""


def run_sweep(cells: list[Cell], out: Path, workers: int | None, reuse: bool, allow_stale: bool, chunk_minutes: float | None, batch: int | None) -> str:
    """Run the missing episodes of ``cells``; ``"done"``, ``"chunk"`` (budget reached) or raises
    KeyboardInterrupt.  Every finished episode is on disk as soon as it ends."""
    from tqdm import tqdm

    from deform_env.parallel import default_workers
    from deform_env.provenance import ROW_SCHEMA, code_version
    from deform_lab.evaluation import evaluate

    known = known_scenarios()
    for name in sorted({c.scenario for c in cells} - known):
        print(f"note: scenario {name!r} is not known to this code version (deform_env.scenarios.SCENARIO_NAMES); its episodes are skipped", flush=True)
    cells = [c for c in cells if c.scenario in known]
    groups = list(dict.fromkeys(c.group for c in cells))
    on_disk = {g.name: read_group(out, g)[1] for g in groups}
    if not reuse:
        full = [f"{rows_path(out, g)} ({len(on_disk[g.name])} rows)" for g in groups if on_disk[g.name]]
        if full:
            raise Refused("these rows files already hold rows: " + ", ".join(full) + "; pass --reuse to complete them, or remove them")
    now = code_version()
    batches: list[tuple[Cell, list[int]]] = []
    for g in groups:
        latest = latest_rows(on_disk[g.name])
        other = Counter(f"{r.get('code_version')} (row schema {r.get('row_schema')})" for r in latest.values() if not reusable(r, False))
        if other and not allow_stale:
            print(f"note: {rows_path(out, g)} holds rows of other code (" + ", ".join(f"{n} of {v}" for v, n in other.items())
                  + f"); the running code is {now} (row schema {ROW_SCHEMA}): those rows are not reused, their episodes run again (--allow-stale reuses them)", flush=True)
        have = {k for k, r in latest.items() if reusable(r, allow_stale)}
        for c in (c for c in cells if c.group == g):
            missing = [k for k in c.seeds if c.key(k) not in have]
            size = batch or 4 * default_workers(len(missing) or 1, workers)
            batches += [(c, missing[i:i + size]) for i in range(0, len(missing), size)]
    rank = {p: k for k, p in enumerate(POLICIES)}
    batches.sort(key=lambda b: rank.get(b[0].policy, len(rank)))  # stable: groups in plan order within a policy
    total = sum(len(s) for _, s in batches)
    for g in groups:
        jobs = sum(len(s) for c, s in batches if c.group == g)
        if jobs:
            start_session(out, g, default_workers(jobs, workers))
    print(f"{total} episodes to run in {len(batches)} batches, code version {now}, rows in {out}", flush=True)
    if not total:
        return "done"
    t0 = time.monotonic()
    budget = None if chunk_minutes is None else 60.0 * chunk_minutes
    per_episode: dict[str, float] = {}  # wall seconds per episode of the group's last batch
    bar = tqdm(total=total, desc="sweep", unit="episode", position=0)
    try:
        for c, seeds in batches:
            elapsed = time.monotonic() - t0
            expected = per_episode.get(c.group.name, 0.0) * len(seeds)
            if budget is not None and bar.n and elapsed + expected > budget:
                tqdm.write(f"chunk budget of {chunk_minutes:g} min reached after {elapsed / 60:.1f} min (the next batch would take about {expected / 60:.1f} min): "
                           f"{bar.n} of {total} episodes run; rerun with --reuse to continue")
                return "chunk"
            tb = time.monotonic()
            rows = evaluate([c.policy], [c.scenario], seeds, num_robots=c.group.num_robots, workers=workers, max_cycles=c.max_cycles,
                            progress=sys.stderr.isatty(), rows_file=rows_path(out, c.group), resume=True, allow_stale=allow_stale)
            per_episode[c.group.name] = (time.monotonic() - tb) / max(1, len(seeds))
            bar.update(len(seeds))
            ok = sum(bool(r.get("success")) for r in rows if r["seed"] in seeds)
            tqdm.write(f"[{c.group.name}] {c.policy} on {c.scenario} (N = {c.group.num_robots}), seeds {_span(seeds)}: "
                       f"{ok} of {len(seeds)} succeeded; {(time.monotonic() - t0) / 60:.1f} min elapsed")
    finally:
        bar.close()
    return "done"


# ------------------------------------------------------------------------------------- report
def _num(row: dict[str, Any], key: str) -> float | None:
    v = row.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return float(v)


def recovery_entries(row: dict[str, Any]) -> float | None:
    """The row's ``recovery_entries`` (top level, or in a ``diagnostics`` dict), or None."""
    v = _num(row, "recovery_entries")
    if v is None and isinstance(row.get("diagnostics"), dict):
        v = _num(row["diagnostics"], "recovery_entries")
    return v


def failure_cause(row: dict[str, Any]) -> str:
    """Why an episode failed, from the row's ``error``, ``collisions`` and ``truncated`` fields."""
    if not row.get("ok", True) or row.get("error"):
        msg = str(row.get("error") or "no message").splitlines()[0]
        return f"error: {msg[:120]}"
    causes = []
    if (_num(row, "collisions") or 0) > 0:
        causes.append(f"collision ({int(_num(row, 'robot_robot_collisions') or 0)} robot-robot, {int(_num(row, 'robot_obstacle_collisions') or 0)} robot-obstacle)")
    if row.get("truncated"):
        t = _num(row, "time")
        causes.append("truncated" + (f" at {t:.1f} s" if t is not None else ""))
    if not causes:
        causes.append("goal not reached" if not row.get("reached_goal") else "not a success")
    return " + ".join(causes)


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """One cell's figures, every one computed from ``rows`` (its episodes done)."""
    n = len(rows)
    k = sum(bool(r.get("success")) for r in rows)
    ok = [r for r in rows if r.get("ok", True)]

    def vals(key: str, src: list[dict[str, Any]] = ok) -> list[float]:
        return [v for v in (_num(r, key) for r in src) if v is not None]

    times = vals("time", [r for r in rows if r.get("success")])
    rec = [v for v in (recovery_entries(r) for r in ok) if v is not None]
    return {
        "n": n, "k": k, "ci": wilson(k, n), "times": times,
        "pair_gap": vals("min_robot_clearance"), "pair_centre": vals("min_pair_distance"), "obstacle_gap": vals("min_obstacle_clearance"),
        "collisions": vals("collisions"), "rr": vals("robot_robot_collisions"), "ro": vals("robot_obstacle_collisions"),
        "below": vals("time_below_d_safe"), "recovery": rec, "ms_mean": vals("policy_ms_mean"), "ms_p95": vals("policy_ms_p95"),
        "failures": sorted((int(r["seed"]), failure_cause(r)) for r in rows if not r.get("success")),
    }


def _mean(v: list[float]) -> float:
    return sum(v) / len(v)


def _std(v: list[float]) -> float:
    m = _mean(v)
    return math.sqrt(sum((x - m) ** 2 for x in v) / len(v))


def _cells_text(s: dict[str, Any], centre_column: bool, recovery_column: bool) -> list[str]:
    dash = "–"
    if not s["n"]:
        return [dash] * (8 + centre_column + recovery_column)
    lo, hi = s["ci"]
    out = [f"{s['k']}", f"{100 * s['k'] / s['n']:.0f} [{100 * lo:.0f}, {100 * hi:.0f}]"]
    out.append(f"{_mean(s['times']):.1f} ± {_std(s['times']):.1f} ({len(s['times'])})" if s["times"] else dash)
    for key in ("pair_gap", "pair_centre", "obstacle_gap") if centre_column else ("pair_gap", "obstacle_gap"):
        out.append(f"{min(s[key]):.3f} / {_mean(s[key]):.3f}" if s[key] else dash)
    if s["collisions"]:
        hit = sum(v > 0 for v in s["collisions"])
        out.append(f"{hit}; {sum(s['collisions']):.0f} ({sum(s['rr']):.0f} / {sum(s['ro']):.0f})")
    else:
        out.append(dash)
    out.append(f"{_mean(s['below']):.1f} / {max(s['below']):.1f}" if s["below"] else dash)
    if recovery_column:
        out.append(f"{_mean(s['recovery']):.1f} / {max(s['recovery']):.0f} ({len(s['recovery'])})" if s["recovery"] else "n/a")
    out.append(f"{_mean(s['ms_mean']):.1f} / {max(s['ms_p95']):.1f}" if s["ms_mean"] and s["ms_p95"] else dash)
    return out


def report(out: Path, cells: list[Cell], doc_dir: Path | None = None) -> str:
    """The Markdown section: the plan, the code versions, one line per cell and the failures,
    every figure taken from the rows on disk (the last row of each planned episode)."""
    from deform_env.episode import D_SAFE
    from deform_env.provenance import code_version

    known = known_scenarios()
    per_cell: dict[Cell, list[dict[str, Any]]] = {}
    provs: dict[str, list[dict[str, Any]]] = {}
    ignored, superseded = 0, 0
    for g in GROUPS:
        _, rows = read_group(out, g)
        provs[g.name] = sessions(out, g)
        latest = latest_rows(rows)
        superseded += len(rows) - len(latest)
        planned: set[tuple] = set()
        for c in (c for c in cells if c.group == g):
            keys = [c.key(k) for k in c.seeds]
            planned.update(keys)
            per_cell[c] = [latest[k] for k in keys if k in latest]
        ignored += sum(k not in planned for k in latest)
    counted = [r for rs in per_cell.values() for r in rs]
    done, planned_total = len(counted), sum(len(c.seeds) for c in cells)
    recovery_column = any(recovery_entries(r) is not None for r in counted)
    centre_column = any(_num(r, "min_pair_distance") is not None for r in counted)
    versions = Counter(str(r.get("code_version")) for r in counted)

    def para(text: str) -> None:
        lines.extend([text, ""])

    rel = os.path.relpath(out, doc_dir) if doc_dir is not None else str(out)
    lines = ["## The sweep: success, safety and compute (`benchmarks/expert_robustness.py`)", ""]
    where = f"[`{rel}/<group>/rows.jsonl`]({rel})" if Path(out).is_dir() else f"`{rel}/<group>/rows.jsonl`"
    lines += ["Written by `benchmarks/expert_robustness.py` from the rows in "
              f"{where}; the script rewrites this section (between the `sweep` markers), "
              "so edit the script, not the text. Rebuild it without running anything: `python benchmarks/expert_robustness.py --report-only`.", ""]
    pol = ", ".join(f"`{p}` ({d})" for p, d in POLICIES.items() if any(c.policy == p for c in cells))
    cap = {c.max_cycles for c in cells} - {None}
    lines.append(f"Plan: {pol} on " + "; ".join(
        f"{g.title} ({', '.join(f'`{s}`' for s in g.scenarios)}) at N = {g.num_robots}, seeds 0–{max(len(c.seeds) for c in cells if c.group == g) - 1}"
        for g in GROUPS if any(c.group == g for c in cells)) + "."
        + (f" **Episodes capped at {', '.join(map(str, sorted(cap)))} steps: a smoke test, not the benchmark.**" if cap else ""))
    lines += ["", f"Episodes done: **{done} of {planned_total}** planned.", ""]
    skipped = sorted({c.scenario for c in cells if c.scenario not in known and not per_cell[c]})
    if skipped:
        para(f"Not run: {', '.join(f'`{s}`' for s in skipped)}, not a scenario of the code that wrote this report.")
    if superseded or ignored:
        para(f"Not counted: {superseded} older rows of episodes run again later, {ignored} rows of episodes outside this plan (another `--seeds` or `--max-cycles`).")
    if not done:
        para("No row yet: run `nohup .venv/bin/python benchmarks/expert_robustness.py --reuse --chunk-minutes 60 &` "
             "(repeat until every episode is done; each run continues where the last stopped).")
        return "\n".join(lines).rstrip() + "\n"
    if len(versions) == 1:
        v = next(iter(versions))
        para(f"Code version of every row: `{v}`.")
    else:
        para(f"**⚠ MIXED CODE VERSIONS: the {done} rows come from {len(versions)} code versions, and the table pools them.** "
             "Rerun with `--reuse` (without `--allow-stale`) to bring every row to the running version. Rows per version: "
             + ", ".join(f"`{v}` {n}" for v, n in versions.most_common()) + ".")
        mixed = [c for c, rs in per_cell.items() if len({r.get("code_version") for r in rs}) > 1]
        if mixed:
            para("Cells that mix versions (marked ⚠ below): " + "; ".join(
                f"`{c.policy}` on {c.scenario} (N = {c.group.num_robots}): " + ", ".join(f"{n} of `{v}`" for v, n in Counter(str(r.get('code_version')) for r in per_cell[c]).most_common())
                for c in mixed) + ".")
    if any(v.endswith(".dirty") for v in versions):
        para("**⚠ Rows marked `.dirty` were made from a working tree with uncommitted changes: their commit alone does not reproduce them, "
             "and rows of one `.dirty` version may come from different uncommitted code. Run the sweep from a clean checkout.**")
    if set(versions) != {code_version()}:
        para(f"The code that wrote this report is `{code_version()}`.")
    for g in GROUPS:
        ss = provs.get(g.name)
        if ss:
            machines = ", ".join(f"{m} ({k} cores)" for m, k in dict.fromkeys((p.get("cpu"), p.get("cores")) for p in ss))
            para(f"`{g.name}`: {len(ss)} session{'s' if len(ss) > 1 else ''} from {ss[0].get('date')} to {ss[-1].get('date')}, "
                 f"workers {', '.join(str(p.get('workers')) for p in ss)}, on {machines}.")
    head = ["policy", "world", "N", "done / planned", "successes", "SR % [95 % CI]", "time of successes (s): mean ± std (n)",
            "min pair gap, surface to surface (m): worst / mean"]
    head += ["min pair distance, centre to centre (m): worst / mean"] if centre_column else []
    head += ["min obstacle gap (m): worst / mean", "contacts: episodes with any; events (robot-robot / robot-obstacle)", f"time below d_safe = {D_SAFE} m centre to centre (s): mean / max"]
    head += ["recovery-mode entries: mean / max (episodes with the field)"] if recovery_column else []
    head += ["policy compute per step (ms): mean / worst p95"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    summaries = {c: summarise(per_cell[c]) for c in cells}
    for c in cells:
        rs, s = per_cell[c], summaries[c]
        flag = " ⚠" if len({r.get("code_version") for r in rs}) > 1 else ""
        note = " (not run: unknown scenario)" if c.scenario not in known and not rs else ""
        lines.append("| " + " | ".join([f"`{c.policy}`", c.scenario, str(c.group.num_robots), f"{s['n']} / {len(c.seeds)}{flag}{note}"] + _cells_text(s, centre_column, recovery_column)) + " |")
    lines += ["", "SR is over the episodes done, with its 95 % Wilson score interval; a success reaches the goal with no contact before the time limit. "
              "The pair gap is `min_robot_clearance`, the smallest distance between two robots' surfaces in the episode (centre distance minus "
              "two radii; negative when they overlap)"
              + ("; the pair distance is `min_pair_distance`, centre to centre (rows that lack it are left out of its column)" if centre_column else "")
              + "; the obstacle gap is `min_obstacle_clearance`, from a robot's surface. "
              "Worst = the smallest over the episodes, mean = the mean of the episodes' minima. Contacts are collision events, `collisions` = "
              "`robot_robot_collisions` + `robot_obstacle_collisions`. "
              + ("" if recovery_column else "Recovery-mode entries: n/a, no row has a `recovery_entries` field (the harness does not export the expert's diagnostics yet). ")
              + "Compute is the policy's `act` time per control step for the whole team (`policy_ms_mean`, `policy_ms_p95` of each episode), measured "
              "inside the sweep, in the sessions named above with that many worker processes and other work sharing the cores: compare rows of this table, not machines "
              "(`benchmarks/expert_step.py` measures it alone)."]
    fails = [c for c in cells if summaries[c]["failures"]]
    lines += ["", "Failures by seed:" if fails else "Failures: none among the episodes done.", ""]
    for c in fails:
        s = summaries[c]
        lines.append(f"* `{c.policy}` on {c.scenario}, N = {c.group.num_robots} ({len(s['failures'])} of {s['n']}): "
                     + "; ".join(f"seed {k} {why}" for k, why in s["failures"]))
    return "\n".join(lines).rstrip() + "\n"


#: the robustness issue's acceptance for the paper profile: the least share of successes on
#: each world of a group (20 of 20, 48 of 50, 9 of 10 with the plan's seeds)
ACCEPT = {"paper_worlds": 1.0, "generated": 0.96, "twelve_robots": 0.9}
ACCEPT_BLOCK = "sweep-acceptance"
#: Table II's DEFORM row when the robustness issue was filed (E_dist gate, s): within 10 % or better
TABLE2_REFERENCE = {("line", "triangle"): 3.2, ("triangle", "square"): 3.1, ("square", "column"): 4.2}
DEFAULT_TABLE2 = ROOT / "docs" / "results" / "table2_rows.json"


def table2_line(path: Path) -> str | None:
    """The acceptance line on Table II's convergence times (:data:`TABLE2_REFERENCE`), from
    ``path`` (Table II's rows), or None without that file."""
    import json

    if not Path(path).exists():
        return None
    rows = [r for r in json.loads(Path(path).read_text()) if r["policy"] == "deform"]
    parts, ok = [], True
    for (a, b), ref in TABLE2_REFERENCE.items():
        t = [r["t_conv_dist"] for r in rows if (r["start"], r["target"]) == (a, b)]
        if not t or any(v is None for v in t):
            ok = False
            parts.append(f"{a} → {b}: not every run converged")
            continue
        m = sum(t) / len(t)
        ok &= m <= 1.1 * ref + 1e-9
        parts.append(f"{a} → {b} {m:.2f} s against {ref} s")
    versions = sorted({str(r.get("code_version")) for r in rows})
    return (f"  * Table II's DEFORM convergence times (E_dist gate, mean of {len(rows) // 12} seeds, `{Path(path).name}`, code version "
            f"{', '.join(f'`{v}`' for v in versions)}) within 10 % of the issue's or better: " + "; ".join(parts) + ": " + ("**met**." if ok else "not met."))


def acceptance(out: Path, cells: list[Cell], table2: Path | None = None) -> str:
    """The ``sweep-acceptance`` block: per profile, the successes per world, and for the paper
    profile each acceptance line of the robustness issue (:data:`ACCEPT`; zero contacts and no
    pair closer than d_safe after the first 2 s; with ``table2``, Table II's rows, the
    convergence times of :func:`table2_line`), met or not, from the rows on disk."""
    from deform_env.episode import D_SAFE

    by: dict[str, list[tuple[Cell, list[dict[str, Any]]]]] = {}
    for g in GROUPS:
        latest = latest_rows(read_group(out, g)[1])
        for c in (c for c in cells if c.group == g):
            by.setdefault(c.policy, []).append((c, [latest[c.key(k)] for k in c.seeds if c.key(k) in latest]))
    lines = []
    for policy, items in by.items():
        rows = [r for _, rs in items for r in rs]
        planned = sum(len(c.seeds) for c, _ in items)
        worlds = "; ".join(f"{c.scenario} (N = {c.group.num_robots}) {sum(bool(r.get('success')) for r in rs)} of {len(rs)}"
                           + ("" if len(rs) == len(c.seeds) else f" (of {len(c.seeds)} planned)") for c, rs in items)
        contacts = sum(1 for r in rows if (_num(r, "collisions") or 0) > 0)
        pair = [v for v in (_num(r, "min_pair_distance") for r in rows) if v is not None]
        settled = [v for v in (_num(r, "min_pair_distance_settled") for r in rows) if v is not None]
        fails = [r for r in rows if not r.get("success")]
        trunc = sum(1 for r in fails if r.get("truncated") and not (_num(r, "collisions") or 0))
        text = (f"* **`{policy}`** ({POLICIES[policy]}), {len(rows)} of {planned} episodes done: {worlds}. "
                f"Episodes with a contact: {contacts}. Closest pair: {min(pair):.3f} m centre to centre" if rows else f"* **`{policy}`**: no episode done")
        if rows:
            text += (f" ({min(settled):.3f} m after the first 2 s)" if settled else "") + "."
            text += f" Failures: {len(fails)}" + (f", {trunc} of them truncations without a contact." if fails else ".")
        lines.append(text)
        if policy != "deform" or not rows:
            continue
        for gname, share in ACCEPT.items():
            part = [(c, rs) for c, rs in items if c.group.name == gname]
            if not part:
                continue
            need = math.ceil(share * len(part[0][0].seeds) - 1e-9)
            done = all(len(rs) == len(c.seeds) for c, rs in part)
            met = done and all(sum(bool(r.get("success")) for r in rs) >= need for c, rs in part)
            title = next(c.group.title for c, _ in part)
            lines.append(f"  * at least {need} of {len(part[0][0].seeds)} on each world of {title}: "
                         + ("**met**" if met else ("not met" if done else "not all run yet")) + ".")
        safe = contacts == 0 and len(settled) == len(rows) and min(settled) >= D_SAFE
        lines.append(f"  * zero contacts and no pair closer than d_safe = {D_SAFE} m after the first 2 s, in every episode done: "
                     + ("**met**" if safe else "not met") + ".")
        t2 = table2_line(table2) if table2 is not None else None
        if t2:
            lines.append(t2)
    return "\n".join(lines)


def write_section(doc: Path, section: str) -> None:
    """Put ``section`` between the sweep markers of ``doc`` (appended with the markers if absent);
    everything outside the markers is kept as it is."""
    text = doc.read_text() if doc.exists() else ""
    block = f"{BEGIN}\n{section.rstrip()}\n{END}"
    i, j = text.find(BEGIN), text.find(END)
    if i >= 0 and j > i:
        text = text[:i] + block + text[j + len(END):]
    else:
        text = text.rstrip("\n") + ("\n\n" if text.strip() else "") + block + "\n"
    doc.parent.mkdir(parents=True, exist_ok=True)
    tmp = doc.with_name(doc.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(doc)


# ------------------------------------------------------------------------------------- main
def _sigterm(signum: int, frame: Any) -> None:
    signal.raise_signal(signal.SIGINT)  # stop as Ctrl-C does: workers stopped, the report written


def _stop_workers() -> None:
    """Stop the worker processes this run started that still run an episode.

    ``deform_env.parallel.iter_parallel`` means to terminate them on Ctrl-C, but it reads the
    pool's ``_processes`` after ``shutdown(wait=False)``, which sets it to None (Python 3.11):
    the clean-up raises AttributeError and the workers would finish their episodes (results
    discarded) before this process could exit."""
    import multiprocessing as mp

    for proc in mp.active_children():
        proc.terminate()
    for proc in mp.active_children():
        proc.join(timeout=5)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=None, help=f"directory of the rows files, one per group (default {DEFAULT_OUT.relative_to(ROOT)})")
    ap.add_argument("--reuse", action="store_true", help="resume: run only the episodes the rows files lack for this code version")
    ap.add_argument("--allow-stale", action="store_true", help="with --reuse: reuse rows of another code version too")
    ap.add_argument("--only", choices=[g.name for g in GROUPS], action="append", default=None, help="run only this group (repeatable)")
    ap.add_argument("--policy", action="append", default=None, help=f"run only this policy (repeatable; {', '.join(POLICIES)})")
    ap.add_argument("--scenario", action="append", default=None, help="run only this world (repeatable)")
    ap.add_argument("--workers", type=int, default=None, help="worker processes (default: every core)")
    ap.add_argument("--chunk-minutes", type=float, default=None, help="start no batch that would end after about M minutes; rerun with --reuse to go on")
    ap.add_argument("--batch", type=int, default=None, help="episodes per evaluate() call (default 4 x workers)")
    ap.add_argument("--report-only", action="store_true", help="rebuild the report from the rows on disk; run nothing")
    ap.add_argument("--doc", default=None, help="Markdown file to write the section into (default: see the module docstring)")
    ap.add_argument("--seeds", type=int, default=None, help="smoke tests: seeds 0..K-1 in every group instead of the plan's")
    ap.add_argument("--max-cycles", type=int, default=None, help="smoke tests: cap every episode at this many steps")
    a = ap.parse_args(argv)
    out = Path(a.out) if a.out else DEFAULT_OUT
    doc = Path(a.doc) if a.doc else (DEFAULT_DOC if a.out is None or out.resolve() == DEFAULT_OUT else out / "robustness.md")
    bad = sorted(set(a.policy or ()) - set(POLICIES))
    if bad:
        ap.error(f"--policy {', '.join(bad)} is not a profile of the sweep ({', '.join(POLICIES)})")
    cells = plan(a.seeds, a.max_cycles, [*PLANNED, *(a.policy or ())])
    for opt, given, known in (("--policy", a.policy, {c.policy for c in cells}), ("--scenario", a.scenario, {c.scenario for c in cells})):
        bad = sorted(set(given or ()) - known)
        if bad:
            ap.error(f"{opt} {', '.join(bad)} is not in the plan ({', '.join(sorted(known))})")
    chosen = [c for c in cells if (not a.only or c.group.name in a.only) and (not a.policy or c.policy in a.policy) and (not a.scenario or c.scenario in a.scenario)]
    if not chosen:
        ap.error("the filters select no part of the plan")
    status = "report"
    if not a.report_only:
        from deform_env.parallel import interruptible

        previous = signal.signal(signal.SIGTERM, _sigterm)
        try:
            with interruptible():
                status = run_sweep(chosen, out, a.workers, a.reuse, a.allow_stale, a.chunk_minutes, a.batch)
        except Refused as e:
            print(f"expert_robustness: error: {e}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            status = "interrupted"
        except AttributeError as e:  # iter_parallel's clean-up after Ctrl-C with workers > 1 (see _stop_workers)
            if not isinstance(e.__context__, KeyboardInterrupt):
                raise
            status = "interrupted"
            print(f"\ninterrupted: the finished episodes are in {out}/<group>/rows.jsonl; rerun with --reuse to continue", file=sys.stderr, flush=True)
        finally:
            signal.signal(signal.SIGTERM, previous)
        if status == "interrupted":
            _stop_workers()
    section = report(out, cells, doc.resolve().parent)
    print(section)
    write_section(doc, section)
    from deform_lab.doc_blocks import markers, write_block

    if markers(ACCEPT_BLOCK)[0] in doc.read_text():
        write_block(doc, ACCEPT_BLOCK, acceptance(out, cells, DEFAULT_TABLE2 if out == DEFAULT_OUT else None))
    print(f"wrote the section of {doc}", flush=True)
    return 130 if status == "interrupted" else 0


if __name__ == "__main__":
    sys.exit(main())
