"""The README's expert-speed table is rendered from the committed rows of
``benchmarks/expert_step.py --out`` (``docs/results/expert_step/*.json``): a hand edit of a
cell, or rows that no longer say what the table says, fail here."""

from __future__ import annotations

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROWS = ROOT / "docs" / "results" / "expert_step"
BEGIN, END = "<!-- expert-speed:begin -->", "<!-- expert-speed:end -->"
BUDGET = {4: "8 / 15 ms", 12: "–", 15: "50 / 100 ms"}


def _span(values: list[float]) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:.1f}" if f"{lo:.1f}" == f"{hi:.1f}" else f"{lo:.1f}–{hi:.1f}"


def _table(cpu: str, solver: str, docs: list[dict]) -> list[str]:
    """The paragraph and table of the runs made on one CPU with one MPC solver."""
    versions = sorted({d["provenance"]["code_version"] for d in docs})
    kernels = sorted({", ".join(f"{k} {v}" for k, v in sorted(d["provenance"]["openblas"].items())) for d in docs if d["provenance"].get("openblas")})
    cell: dict[tuple[int, int, int], list[tuple[float, float]]] = {}
    for d in docs:
        for t in d["team"]:
            cell.setdefault((d["load"], t["num_robots"], t["workers"]), []).append((t["median_ms"], t["p95_ms"]))
    quiet = sum(1 for d in docs if d["load"] == 0)
    loads = sorted({d["load"] for d in docs if d["load"] > 0})
    runs = {k: sum(1 for d in docs if d["load"] == k) for k in loads}

    def fig(load: int, n: int, w: int) -> str:
        rs = cell.get((load, n, w), [])
        if not rs:
            return "–"
        return f"{_span([m for m, _ in rs])} / {_span([p for _, p in rs])} ms"

    return [
        f"**{cpu}, {solver}** ({len(docs)} runs of `benchmarks/expert_step.py --steps 300`, code version {', '.join(f'`{v}`' for v in versions)}; "
        f"OpenBLAS kernels: {'; '.join(kernels) if kernels else 'not recorded'}; {quiet} with nothing else on the machine, "
        + ", ".join(f"{runs[k]} with {k} busy process{'es' if k > 1 else ''} beside it" for k in loads)
        + "). Team compute per 0.1 s step on `obstacle_rich`, median / p95 (the range over the runs):",
        "",
        "| N | quiet, 1 process | quiet, 2 processes | " + " | ".join(f"{k} busy, 2 processes" for k in loads) + " | the robustness issue asks |",
        "|---|---|---|" + "---|" * len(loads) + "---|",
        *(f"| {n} | {fig(0, n, 1)} | {fig(0, n, 2)} | " + " | ".join(fig(k, n, 2) for k in loads) + f" | {BUDGET[n]} |" for n in (4, 12, 15)),
    ]


def render() -> str:
    """The table block, from the rows files: one table per CPU the runs were made on and MPC
    solver they timed (rows before the ``solver`` field timed IPOPT, the default then)."""
    docs = [json.loads(p.read_text()) for p in sorted(ROWS.glob("*.json"))]
    groups: dict[tuple[str, str], list[dict]] = {}
    for d in docs:
        for solver in sorted({t.get("solver", "ipopt") for t in d["team"]}):
            part = dict(d, team=[t for t in d["team"] if t.get("solver", "ipopt") == solver])
            groups.setdefault((d["provenance"]["cpu"], solver), []).append(part)
    cpus = {cpu for cpu, _ in groups}
    head = (f"Rows: [`docs/results/expert_step/`](docs/results/expert_step), {len(docs)} runs on CPUs of {len(cpus)} names (each row file names its CPU "
            "and each team row its MPC solver; fatrop is the default since expert 0.5.0, IPOPT before).")
    order = sorted(groups, key=lambda k: (k[0], k[1] != "fatrop", k[1]))
    return "\n\n".join([head, *("\n".join(_table(cpu, solver, groups[(cpu, solver)])) for cpu, solver in order), *_ratios(docs)])


def _ratios(docs: list[dict]) -> list[str]:
    """IPOPT's time over fatrop's, from the runs that timed both (``--solvers fatrop,ipopt``):
    the two solvers in the same run, one after the other."""
    both = [d for d in docs if {t.get("solver", "ipopt") for t in d["team"]} >= {"fatrop", "ipopt"}]
    if not both:
        return []
    cell: dict[tuple[int, int], list[tuple[float, float]]] = {}
    for d in both:
        t = {(r["solver"], r["num_robots"], r["workers"]): r for r in d["team"]}
        for (sv, n, w), r in t.items():
            if sv == "fatrop" and ("ipopt", n, w) in t:
                ip = t[("ipopt", n, w)]
                cell.setdefault((n, w), []).append((ip["median_ms"] / r["median_ms"], ip["p95_ms"] / r["p95_ms"]))
    cpus = sorted({d["provenance"]["cpu"] for d in both})
    quiet = sum(1 for d in both if d["load"] == 0)
    lines = [
        f"IPOPT's time over fatrop's in the same run ({len(both)} runs timing both, {quiet} of them quiet, on {', '.join(cpus)}), median / p95 (the range over the runs):",
        "",
        "| N | 1 process | 2 processes |",
        "|---|---|---|",
    ]
    for n in sorted({n for n, _ in cell}):
        figs = []
        for w in (1, 2):
            rs = cell.get((n, w), [])
            figs.append(f"{_span([a for a, _ in rs])} / {_span([b for _, b in rs])}" if rs else "–")
        lines.append(f"| {n} | {figs[0]} | {figs[1]} |")
    return ["\n".join(lines)]


def test_the_readme_expert_speed_table_matches_its_rows():
    text = (ROOT / "README.md").read_text()
    m = re.search(re.escape(BEGIN) + r"\n(.*?)\n" + re.escape(END), text, re.S)
    assert m, "README.md lacks the expert-speed markers"
    assert m.group(1) == render(), "README's expert-speed table differs from docs/results/expert_step/*.json: paste render() between the markers"
