"""The figures the discussion of Tables II and III quotes, generated from their rows.

``docs/results/table2.md`` and ``table3.md`` discuss whether our results order the methods as
the paper does.  Every number that discussion needs is written here, from the rows, into the
document's ``table2-findings`` / ``table3-findings`` block (:mod:`deform_lab.doc_blocks`), so
the hand-written text around it states no figure of its own and a new run of the tables
rewrites the findings with it (``deform bench table2|table3 --render-only``).

Conventions: a mean convergence time is over the runs that converged (as in the table), and
two means within :data:`TIE` s count as a tie; a Table III time is the mean over the
successful episodes.
"""

from __future__ import annotations

import itertools
from collections import defaultdict
from typing import Any

import numpy as np

from .paper_data import SHAPES

__all__ = ["TIE", "SHAPES", "table2_findings", "table3_findings", "FINDINGS"]

#: two mean times closer than this (s) are a tie
TIE = 0.05
GATES = (("t_conv_dist", "E_dist"), ("t_conv_sim", "E_sim"))
#: the methods Table II's paper names (DEFORM and the three baselines)
RIVALS = ("park", "quan", "orca")
#: the three transitions the paper's Table II reports
PAPER_PAIRS = (("P1", "P2"), ("P2", "P3"), ("P3", "P4"))


def _labels() -> tuple[dict[str, str], dict[str, str]]:
    from .paper_data import TABLE2_LABELS, TABLE3_LABELS

    short = {"deform": "DEFORM", "deform-released": "the released-code profile", "deform-no-assign": "DEFORM without task assignment",
             "deform-no-reconfig": "DEFORM without reconfiguration", "deform-no-refine": "DEFORM without goal refinement",
             "park": "Park-style", "quan": "Quan-style", "orca": "ORCA", "convex-region": "convex-region",
             "path-follower": "the path follower"}
    return {k: short.get(k, v) for k, v in TABLE2_LABELS.items()}, {k: short.get(k, v) for k, v in TABLE3_LABELS.items()}


def _s(x: float) -> str:
    return f"{x:.2f}"


def _pair(a: str, b: str) -> str:
    return f"{a}→{b}"


def _count(k: int, n: int) -> str:
    return f"{k} of {n}"


# --------------------------------------------------------------------------------- Table II
def _times(rows: list[dict[str, Any]]) -> dict[tuple[str, str, str, str], list[float | None]]:
    """(policy, gate key, start, target) -> the runs' convergence times (None: did not converge)."""
    inv = {v: k for k, v in SHAPES.items()}
    out: dict[tuple, list] = defaultdict(list)
    for r in sorted(rows, key=lambda r: (r["policy"], r["start"], r["target"], r["seed"])):
        for key, _ in GATES:
            out[(r["policy"], key, inv[r["start"]], inv[r["target"]])].append(r[key])
    return out


def _mean(vals: list[float | None]) -> float | None:
    ok = [v for v in vals if v is not None]
    return float(np.mean(ok)) if ok else None


def _faster(x: float | None, y: float | None) -> bool:
    """Whether mean time ``x`` beats ``y`` by more than :data:`TIE` (both converged somewhere)."""
    return x is not None and y is not None and x < y - TIE


def table2_findings(rows: list[dict[str, Any]]) -> str:
    """The ``table2-findings`` block: who converges fastest per transition and gate, DEFORM
    against its ablation without task assignment and against the paper, runs that did not
    converge, and runs with a collision."""
    label, _ = _labels()
    t = _times(rows)
    present = {r["policy"] for r in rows}
    pairs = [(a, b) for a, b in itertools.product(SHAPES, SHAPES) if a != b]
    rivals = [p for p in RIVALS if p in present]
    out: list[str] = []
    if "deform" not in present:
        return "No DEFORM rows."
    n_seeds = len(t[("deform", "t_conv_dist", "P1", "P2")])
    for key, gate in GATES:
        wins, lost, ties = 0, [], []
        for a, b in pairs:
            d = _mean(t[("deform", key, a, b)])
            best = [(p, _mean(t[(p, key, a, b)])) for p in rivals]
            faster = [(p, m) for p, m in best if m is not None and d is not None and m < d - TIE]
            tied = [(p, m) for p, m in best if m is not None and d is not None and abs(m - d) <= TIE]
            if faster:
                lost.append(f"{_pair(a, b)} ({'; '.join(f'{label[p]} {_s(m)} s' for p, m in faster)}; DEFORM {_s(d)} s)")
            elif tied:
                ties.append(f"{_pair(a, b)} ({'; '.join(f'{label[p]} {_s(m)} s' for p, m in tied)}; DEFORM {_s(d)} s)")
            else:
                wins += 1
        line = (f"* **{gate} gate, fastest mean among DEFORM, {', '.join(label[p] for p in rivals[:-1])} and {label[rivals[-1]]}:** DEFORM in "
                f"{_count(wins, len(pairs))} transitions")
        line += (f"; a rival is faster on {'; '.join(lost)}" if lost else "") + (f"; within {TIE} s on {'; '.join(ties)}" if ties else "") + "."
        out.append(line)
    # the paper's three transitions
    cols = " / ".join(_pair(a, b) for a, b in PAPER_PAIRS)
    for key, gate in GATES:
        parts = []
        for p in ["deform", "deform-released", *rivals, "deform-no-assign"]:
            if p not in present:
                continue
            cells = []
            for a, b in PAPER_PAIRS:
                vals = t[(p, key, a, b)]
                m = _mean(vals)
                ok = sum(v is not None for v in vals)
                cells.append(("never" if m is None else f"{m:.2f}") + ("" if ok == len(vals) else f" ({ok} of {len(vals)} converged)"))
            parts.append(f"{label[p]} {' / '.join(cells)} s")
        out.append(f"* **{cols}, {gate} gate:** " + "; ".join(parts) + ".")
    # the ablation without task assignment against DEFORM
    if "deform-no-assign" in present:
        for key, gate in GATES:
            groups: dict[str, list[str]] = defaultdict(list)
            for a, b in pairs:
                d, m = _mean(t[("deform", key, a, b)]), _mean(t[("deform-no-assign", key, a, b)])
                if m is None:
                    groups["never converges"].append(_pair(a, b))
                elif abs(m - d) <= TIE:
                    groups[f"within {TIE} s of DEFORM"].append(f"{_pair(a, b)} ({_s(m)} against {_s(d)} s)")
                elif m < d:
                    groups["faster than DEFORM"].append(f"{_pair(a, b)} ({_s(m)} against {_s(d)} s)")
                else:
                    groups["slower than DEFORM"].append(f"{_pair(a, b)} ({_s(m)} against {_s(d)} s)")
            text = "; ".join(f"{k} on {len(v)}: {', '.join(v)}" for k, v in sorted(groups.items(), key=lambda kv: -len(kv[1])))
            out.append(f"* **Without task assignment, {gate} gate** (means over its converged runs): {text}.")
    # Park-style against Quan-style
    if {"park", "quan"} <= present:
        for key, gate in GATES:
            park_faster = [_pair(a, b) for a, b in pairs if _faster(_mean(t[("park", key, a, b)]), _mean(t[("quan", key, a, b)]))]
            quan_faster = [_pair(a, b) for a, b in pairs if _faster(_mean(t[("quan", key, a, b)]), _mean(t[("park", key, a, b)]))]
            out.append(f"* **Park-style against Quan-style, {gate} gate:** Park-style faster on {len(park_faster)} of {len(pairs)}"
                       + (f" ({', '.join(park_faster)})" if 0 < len(park_faster) < len(pairs) else "")
                       + f", Quan-style faster on {len(quan_faster)}" + (f" ({', '.join(quan_faster)})" if 0 < len(quan_faster) < len(pairs) else "") + ".")
    # against the paper
    from .paper_data import PAPER_TABLE2

    paper = {"deform": "DEFORM (paper)", "deform-released": "DEFORM (paper)", "park": "Park's [9]", "quan": "Quan's [5]"}
    ratios = []
    for p, name in paper.items():
        if p not in present:
            continue
        r = [PAPER_TABLE2[name][f"{a}->{b}"] / _mean(t[(p, "t_conv_dist", a, b)]) for a, b in PAPER_PAIRS if _mean(t[(p, "t_conv_dist", a, b)])]
        if r:
            ratios.append(f"{label[p]} {min(r):.1f}–{max(r):.1f}x (against the paper's {name.replace(' (paper)', '')} row)")
    if ratios:
        out.append("* **The paper's time divided by ours**, on its three transitions, E_dist gate: " + "; ".join(ratios) + ".")
    # convergence and collisions
    never = []
    for p in sorted(present, key=lambda p: list(label).index(p) if p in label else 99):
        miss = [(a, b, sum(v is None for v in t[(p, "t_conv_dist", a, b)]), len(t[(p, "t_conv_dist", a, b)])) for a, b in pairs]
        miss = [m for m in miss if m[2]]
        if miss:
            never.append(f"{label[p]} in {sum(m[2] for m in miss)} of {sum(len(t[(p, 't_conv_dist', a, b)]) for a, b in pairs)} runs "
                         f"({', '.join(f'{_pair(a, b)} {k} of {n}' for a, b, k, n in miss)})")
    out.append("* **Runs that did not converge within the limit (E_dist gate):** " + ("; ".join(never) if never else "none") + "; every other method converged in every run.")
    hits = {p: sum(1 for r in rows if r["policy"] == p and r.get("collisions", 0) > 0) for p in present}
    n_runs = {p: sum(1 for r in rows if r["policy"] == p) for p in present}
    hit = [f"{label[p]} in {hits[p]} of {n_runs[p]} runs" for p in sorted(hits, key=lambda p: list(label).index(p) if p in label else 99) if hits[p]]
    out.append("* **Runs with a collision:** " + ("; ".join(hit) if hit else "none") + "; none for every other method.")
    head = f"Figures from the rows above ({n_seeds} seeds per transition; means over the converged runs; two means within {TIE} s are a tie):"
    return "\n".join([head, "", *out])


# -------------------------------------------------------------------------------- Table III
def _episodes(rows: list[dict[str, Any]], policy: str, scenario: str) -> list[dict[str, Any]]:
    return sorted((r for r in rows if r["policy"] == policy and r["scenario"] == scenario), key=lambda r: r["seed"])


def _seeds(rs: list[dict[str, Any]]) -> str:
    s = [int(r["seed"]) for r in rs]
    return ("seed " if len(s) == 1 else "seeds ") + ", ".join(map(str, s))


def _fail_kinds(rs: list[dict[str, Any]]) -> list[str]:
    """The failures of some episodes, by kind, with their seeds."""
    kinds: dict[str, list[dict]] = defaultdict(list)
    for r in rs:
        if r.get("success"):
            continue
        rr, ro = int(r.get("robot_robot_collisions", 0)), int(r.get("robot_obstacle_collisions", 0))
        reach = "reached the goal" if r.get("reached_goal") else "truncated"
        contact = "without a contact" if rr + ro == 0 else ("with robot-robot and robot-obstacle contacts" if rr and ro else
                                                             ("with robot-robot contacts" if rr else "with robot-obstacle contacts"))
        kinds[f"{reach} {contact}"].append(r)
    return [f"{len(v)} {k} ({_seeds(v)})" for k, v in kinds.items()]


def table3_findings(rows: list[dict[str, Any]]) -> str:
    """The ``table3-findings`` block, per world: successes and how each method failed, and
    DEFORM's success rate, time and e_sim against every other method."""
    _, label = _labels()
    from .paper_data import PAPER_TABLE3, TABLE3_POLICIES

    present = [p for p in TABLE3_POLICIES if any(r["policy"] == p for r in rows)]
    if "deform" not in present:
        return "No DEFORM rows."
    out = ["Figures from the rows above (time: the mean over the successful episodes):", ""]
    for sc in ("corridor", "obstacle_rich"):
        eps = {p: _episodes(rows, p, sc) for p in present}
        eps = {p: v for p, v in eps.items() if v}
        if "deform" not in eps:
            continue
        sr = {p: sum(bool(r.get("success")) for r in v) for p, v in eps.items()}
        tm = {p: (float(np.mean([r["time"] for r in v if r.get("success")])) if sr[p] else None) for p, v in eps.items()}
        es = {p: float(np.mean([r["e_sim_own"] for r in v])) if all(np.isfinite(r.get("e_sim_own", np.nan)) for r in v) else None for p, v in eps.items()}
        out.append(f"**{sc}.**")
        out.append("* Successes: " + "; ".join(f"{label[p]} {_count(sr[p], len(v))}" for p, v in eps.items()) + ".")
        fails = [f"{label[p]}: {', '.join(_fail_kinds(v))}" for p, v in eps.items() if sr[p] < len(v)]
        out.append("* Failures: " + ("; ".join(fails) if fails else "none") + ".")
        d = sr["deform"] / len(eps["deform"])
        better = [label[p] for p in eps if p != "deform" and sr[p] / len(eps[p]) > d]
        worse = [label[p] for p in eps if p != "deform" and sr[p] / len(eps[p]) < d]
        out.append(f"* Success rate against DEFORM's: higher for {', '.join(better) or 'none'}; lower for {', '.join(worse) or 'none'}; the same for the others.")
        if tm["deform"] is not None:
            order = sorted((p for p in eps if tm[p] is not None), key=lambda p: tm[p])
            faster = [f"{label[p]} {tm[p]:.1f} s" for p in order if tm[p] < tm["deform"] - TIE]
            slower = [f"{label[p]} {tm[p]:.1f} s" for p in order if tm[p] > tm["deform"] + TIE]
            out.append(f"* Time: DEFORM {tm['deform']:.1f} s; faster: {', '.join(faster) or 'none'}; slower: {', '.join(slower) or 'none'}"
                       + ("; no success, so no time: " + ", ".join(label[p] for p in eps if tm[p] is None) if any(tm[p] is None for p in eps) else "") + ".")
        if es["deform"] is not None:
            lower = [f"{label[p]} {es[p]:.3f}" for p in eps if p != "deform" and es[p] is not None and es[p] < es["deform"]]
            higher = [f"{label[p]} {es[p]:.3f}" for p in eps if p != "deform" and es[p] is not None and es[p] > es["deform"]]
            out.append(f"* e_sim: DEFORM {es['deform']:.3f}; lower: {', '.join(lower) or 'none'}; higher: {', '.join(higher) or 'none'}.")
        sr_p, t_p, _, es_p = PAPER_TABLE3[sc]["DEFORM (paper)"]
        if tm["deform"] is not None:
            out.append(f"* The paper's DEFORM: {sr_p} % success, {t_p} s, e_sim {es_p}; ours {100 * d:.0f} %, {tm['deform']:.1f} s, e_sim {es['deform']:.3f}.")
        out.append("")
    return "\n".join(out).rstrip()


#: the findings block of each table: rows -> Markdown
FINDINGS = {"table2": table2_findings, "table3": table3_findings}
