"""The robustness sweep's report, from the rows on disk: the section between the ``sweep``
markers of ``docs/results/robustness.md`` and its ``sweep-acceptance`` block (the robustness
issue's acceptance lines, met or not).
"""

from __future__ import annotations

import math
import os
from collections import Counter
from pathlib import Path
from typing import Any

from robustness_plan import BEGIN, END, GROUPS, POLICIES, ROOT, Cell, _span, known_scenarios, latest_rows, read_group, sessions, wilson  # noqa: F401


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
        latest = latest_rows(rows)
        superseded += len(rows) - len(latest)
        planned: set[tuple] = set()
        for c in (c for c in cells if c.group == g):
            keys = [c.key(k) for k in c.seeds]
            planned.update(keys)
            per_cell[c] = [latest[k] for k in keys if k in latest]
        ignored += sum(k not in planned for k in latest)
        provs[g.name] = sessions(out, g, [k for k in latest if k in planned])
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
              "so edit `benchmarks/robustness_report.py`, not the text. Rebuild it without running anything: `python benchmarks/expert_robustness.py --report-only`.", ""]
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
