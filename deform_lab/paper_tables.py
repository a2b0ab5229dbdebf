"""Reproductions of the paper's Table II (formation convergence) and Table III (confined worlds).

``deform bench table2 [--repeats 5] [--out docs/results]``
    The 12 transitions among the N = 4 library shapes in open space (P1 line, P2 triangle,
    P3 square, P4 column): the team starts in shape a (seeded start perturbation: 5 cm, 2 deg),
    the controller is commanded shape b; the convergence time is the first time after which the
    formation error stays below the threshold for 2 s — E_dist <= 0.4 m (the DEFORM code's own
    "converged" gate) and, separately, E_sim <= 0.02 — against the controller's own target
    (for DEFORM: the commanded shape with its optimal-transport assignment).  Runs that never
    converge within 120 s are reported as such.

``deform bench table3 [--episodes 20] [--out docs/results]``
    ``corridor`` and ``obstacle_rich``, seeded runs per method: success rate (Wilson 95 %),
    time of the successful runs, e_dist and e_sim (time-averaged at 0.5 s) against the method's
    own target, via :func:`deform_lab.evaluation.evaluate`.

Every run goes through :func:`deform_env.rollout.rollout`; the convergence runs sample the
errors with a hook that ends the run once both gates have held for 2 s.

Both write Markdown tables with the paper's numbers beside ours.  The tables are made from the
rows alone (:func:`render_table2`, :func:`render_table3`: readable method names, the paper's
rows, no timing), so ``deform bench table2|table3 --render-only [--out DIR]`` rewrites the
generated blocks of ``DIR/table2.md`` / ``DIR/table3.md`` (between ``<!-- table2:begin -->``
and ``<!-- table2:end -->``, and likewise for table3) from ``DIR/table2_rows.json`` /
``DIR/table3_rows.json`` without running anything (:func:`render_doc_table`);
``tests/test_paper_tables_render.py`` checks that the committed documents match their rows.
"""

from __future__ import annotations

import itertools
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from deform_env import parallel_env
from deform_env.metrics import convergence_time, formation_distance_error, similarity_error
from deform_env.parallel import process_pool
from deform_env.registry import make_policy
from deform_env.rollout import rollout
from deform_env.scenarios import builtin_scenario

__all__ = [
    "TRANSITION_POLICIES", "TABLE3_POLICIES", "TABLE2_SHOWN", "TABLE2_LABELS", "TABLE3_LABELS", "run_transition", "table2", "table3",
    "render_table2", "render_table3", "render_doc_table", "figures", "PAPER_TABLE2", "PAPER_TABLE3",
]

SHAPES = {"P1": "line", "P2": "triangle", "P3": "square", "P4": "column"}

#: the paper's Table II, seconds
PAPER_TABLE2 = {
    "Quan's [5]": {"P1->P2": 39.0, "P2->P3": 47.1, "P3->P4": 52.7},
    "Park's [9]": {"P1->P2": 72.6, "P2->P3": 59.9, "P3->P4": 70.2},
    "DEFORM (paper)": {"P1->P2": 12.5, "P2->P3": 12.6, "P3->P4": 14.6},
}

#: the paper's Table III: SR %, time s, e_dist, e_sim
PAPER_TABLE3 = {
    "corridor": {"Park's [9]": (80, 121.17, 2.65, 0.25), "Quan's [5]": (95, 82.54, None, 0.26), "DEFORM (paper)": (100, 77.28, 1.9, 0.11)},
    "obstacle_rich": {"Park's [9]": (75, 250.28, 2.51, 0.23), "Quan's [5]": (95, 142.32, None, 0.22), "DEFORM (paper)": (100, 142.16, 1.72, 0.079)},
}


#: the policies of the convergence experiments (registry keys; each is made with
#: ``target_formation=``).  With a commanded shape, ``convex-region``, ``deform-no-reconfig`` and
#: ``deform-no-refine`` are the expert by construction (what they change acts only while
#: navigating); they are run anyway, and their rows must equal the expert's.
TRANSITION_POLICIES: tuple[str, ...] = (
    "deform", "deform-released", "deform-no-reconfig", "deform-no-assign", "deform-no-refine", "park", "quan", "convex-region", "orca",
)

#: the policies of Table III (registry keys), in the table's order
TABLE3_POLICIES: tuple[str, ...] = (
    "deform", "deform-released", "deform-no-reconfig", "deform-no-assign", "deform-no-refine",
    "park", "quan", "convex-region", "orca", "path-follower",
)

#: Table II's readable method names (registry key -> label); a key not here is shown as itself
TABLE2_LABELS: dict[str, str] = {
    "deform": "DEFORM, paper profile",
    "deform-released": "DEFORM, released-code profile",
    "deform-no-reconfig": "DEFORM without reconfiguration (ablation)",
    "deform-no-assign": "DEFORM without task assignment (ablation)",
    "deform-no-refine": "DEFORM without goal refinement (ablation)",
    "park": "Park-style (PSO, fixed slots)",
    "quan": "Quan-style (L-BFGS, Laplacian similarity)",
    "convex-region": "convex-region templates (Alonso-Mora-style)",
    "orca": "Virtual structure + ORCA",
}

#: the methods of ``docs/results/table2.md``, in its order: with a commanded shape the others of
#: :data:`TRANSITION_POLICIES` are the expert by construction (the rendered note checks it)
TABLE2_SHOWN: tuple[str, ...] = ("deform", "deform-released", "deform-no-assign", "park", "quan", "orca")

#: Table III's readable method names (registry key -> label); a key not here is shown as itself
TABLE3_LABELS: dict[str, str] = {
    "deform": "DEFORM, paper profile",
    "deform-released": "DEFORM, released-code profile",
    "deform-no-reconfig": "DEFORM without reconfiguration",
    "deform-no-assign": "DEFORM without task assignment",
    "deform-no-refine": "DEFORM without goal refinement (Eq. 4)",
    "park": "Park-style (PSO)",
    "quan": "Quan-style (L-BFGS, Laplacian)",
    "convex-region": "convex-region templates (Alonso-Mora-style)",
    "orca": "virtual structure + ORCA",
    "path-follower": "path follower (no formation)",
}


class FormationErrors:
    """A rollout hook: every ``every`` steps, E_dist and E_sim of the team against the policy's
    own target and its formation name; with ``gates`` it ends the run once every gate
    ``(metric, threshold)`` has held for ``hold`` s."""

    def __init__(self, every: int = 5, gates: tuple[tuple[str, float], ...] = (), hold: float = 2.0) -> None:
        self.every, self.gates, self.hold = every, gates, hold
        self.rec: dict[str, list] = {"t": [], "e_dist": [], "e_sim": [], "formation": []}

    def on_step(self, env: Any, step: Any) -> bool:
        if step.index % self.every:
            return False
        tgt = step.target
        goal = np.asarray(tgt["positions"], float)
        p = env.world.positions
        self.rec["t"].append(step.index * env.physics_config.dt)
        self.rec["e_dist"].append(formation_distance_error(p, goal))
        self.rec["e_sim"].append(similarity_error(p, goal))
        self.rec["formation"].append(tgt.get("name"))
        return bool(self.gates) and all(self.converged(m, th) is not None for m, th in self.gates)

    def converged(self, metric: str, threshold: float) -> float | None:
        """The convergence time (s) of ``metric`` at ``threshold``, or None."""
        return convergence_time(np.array(self.rec["t"]), np.array(self.rec[metric]), threshold, self.hold)


def _open_start(start: str) -> dict:
    sc = builtin_scenario("open").to_dict()
    sc["team"]["formation"] = start
    return sc


def run_transition(policy: str, start: str, target: str, seed: int, t_max: float = 120.0) -> dict[str, Any]:
    """One formation transition in open space; convergence times (s) or None."""
    env = parallel_env(scenario=_open_start(start), num_robots=4)
    env.max_cycles = int(round(t_max / env.physics_config.dt))
    errors = FormationErrors(5, (("e_dist", 0.4), ("e_sim", 0.02)))
    t0 = time.perf_counter()
    ep = rollout(env, make_policy(policy, target_formation=target), seed, hooks=[errors])
    return {
        "policy": policy, "start": start, "target": target, "seed": seed,
        "t_conv_dist": errors.converged("e_dist", 0.4),
        "t_conv_sim": errors.converged("e_sim", 0.02),
        "collisions": int(sum(i["collision_count"] for i in ep.infos.values())),
        "wall_s": time.perf_counter() - t0,
    }


def _job(args):
    return run_transition(*args)


def _fmt(vals: list[float | None]) -> str:
    """Convergence times (s, None: never converged) as ``mean ± std`` of those that converged,
    ``(k/n)`` when only k of the n did, ``never`` when none did."""
    ok = [v for v in vals if v is not None]
    if not ok:
        return "never"
    s = f"{np.mean(ok):.1f} ± {np.std(ok):.1f}"
    return s if len(ok) == len(vals) else f"{s} ({len(ok)}/{len(vals)})"


def _paper_label(name: str) -> str:
    """A row of the paper's tables, marked as such: ``Park's [9]`` -> ``Park's [9] (paper)``."""
    return name if name.endswith("(paper)") else f"{name} (paper)"


def _seed_list(seeds: list[int]) -> str:
    """``[0, 1, 2]`` -> ``"0-2"``; seeds that are not a contiguous range are listed."""
    seeds = sorted(set(seeds))
    if seeds and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}" if len(seeds) > 1 else f"{seeds[0]}"
    return ", ".join(map(str, seeds))


def _shown(rows: list[dict], policies: list[str] | tuple[str, ...]) -> list[str]:
    """``policies`` that have rows, in their order."""
    present = {r["policy"] for r in rows}
    return [p for p in policies if p in present]


def _table2_same_runs(rows: list[dict], policy: str, ref: str) -> tuple[int, int]:
    """``(same, n)``: of the ``n`` runs of ``policy``, how many have the convergence times (s) of
    ``ref``'s run with the same start, target and seed (a run ``ref`` lacks counts as different)."""
    times = lambda r: (r["t_conv_dist"], r["t_conv_sim"])  # noqa: E731
    refs = {(r["start"], r["target"], r["seed"]): times(r) for r in rows if r["policy"] == ref}
    mine = [r for r in rows if r["policy"] == policy]
    return sum(refs.get((r["start"], r["target"], r["seed"])) == times(r) for r in mine), len(mine)


def render_table2(rows: list[dict[str, Any]], policies: list[str] | tuple[str, ...] | None = None) -> str:
    """Table II as Markdown, from the rows of :func:`run_transition` only (deterministic).

    One line per method and gate with the convergence time in seconds, mean ± std over the runs
    that converged (``(k/n)`` when only k of n did; ``never`` when none did), for each of the 12
    transitions; then the paper's rows (seconds) and a note: the number of runs, their seeds and
    how the methods left out compare with ``deform``.  ``policies``: registry keys in table
    order (default :data:`TABLE2_SHOWN`); a key without rows is left out.
    """
    names = list(SHAPES)
    pairs = [(a, b) for a, b in itertools.product(names, names) if a != b]
    inv = {v: k for k, v in SHAPES.items()}
    shown = _shown(rows, TABLE2_SHOWN if policies is None else policies)
    lines = ["| method | " + " | ".join(f"{a}→{b}" for a, b in pairs) + " |", "|---|" + "---|" * len(pairs)]
    for p in shown:
        for metric, gate in (("t_conv_dist", "E_dist <= 0.4 m"), ("t_conv_sim", "E_sim <= 0.02")):
            cells = []
            for a, b in pairs:
                vals = [r[metric] for r in rows if r["policy"] == p and inv[r["start"]] == a and inv[r["target"]] == b]
                cells.append(_fmt(vals))
            lines.append(f"| {TABLE2_LABELS.get(p, p)} ({gate}) | " + " | ".join(cells) + " |")
    for name, vals in PAPER_TABLE2.items():
        lines.append(f"| {_paper_label(name)} | " + " | ".join(f"{vals[f'{a}->{b}']}" if f"{a}->{b}" in vals else "" for a, b in pairs) + " |")
    note = f"{len(rows)} runs in the rows, seeds {_seed_list([r['seed'] for r in rows])}"
    hidden = [p for p in dict.fromkeys(r["policy"] for r in rows) if p not in shown]
    if hidden and "deform" in shown:
        counts = {p: _table2_same_runs(rows, p, "deform") for p in hidden}
        parts = [f"`{p}` ({same} of {n} runs)" for p, (same, n) in counts.items()]
        note += "; not shown, with the convergence times of `deform`'s run of the same start, target and seed: " + ", ".join(parts)
    elif hidden:
        note += "; not shown: " + ", ".join(f"`{p}`" for p in hidden)
    return "\n".join(lines) + "\n\n" + note + "."


def render_table3(rows: list[dict[str, Any]], policies: list[str] | tuple[str, ...] | None = None) -> str:
    """Table III as Markdown, from the episode rows of :func:`~deform_lab.evaluation.evaluate`
    only (deterministic).

    Per scenario (``corridor``, ``obstacle_rich``) one line per method: episodes, success rate in
    % with its Wilson 95 % interval, time in s (successful runs), e_dist in m, e_sim and
    collisions (mean ± std over every run); then the paper's rows and a note with the number of
    episodes and each method's seeds.  ``policies``: registry keys in table order (default
    :data:`TABLE3_POLICIES`); a key without rows is left out.
    """
    from .evaluation import aggregate

    shown = _shown(rows, TABLE3_POLICIES if policies is None else policies)
    rows = [r for r in rows if r["policy"] in shown]
    agg = sorted(aggregate(rows), key=lambda a: shown.index(a["policy"]))
    lines = ["| scenario | method | n | SR % [95 % CI] | time (s) | e_dist (m) | e_sim | collisions |", "|---|---|---|---|---|---|---|---|"]

    def ms(a: dict, k: str) -> str:
        mu, sd = a[f"{k}_mean"], a[f"{k}_std"]
        return "–" if not np.isfinite(mu) else f"{mu:.3g} ± {sd:.2g}"

    for sc in ("corridor", "obstacle_rich"):
        for a in (x for x in agg if x["scenario"] == sc):
            lines.append(f"| {sc} | {TABLE3_LABELS.get(a['policy'], a['policy'])} | {a['episodes']} | "
                         f"{100 * a['success_rate']:.0f} [{100 * a['sr_ci_low']:.0f}, {100 * a['sr_ci_high']:.0f}] | "
                         f"{ms(a, 'time')} | {ms(a, 'e_dist_own')} | {ms(a, 'e_sim_own')} | {ms(a, 'collisions')} |")
        for m, (sr, t, ed, es) in PAPER_TABLE3[sc].items():
            lines.append(f"| {sc} | {_paper_label(m)} | 20 | {sr} | {t} | {ed if ed is not None else '–'} | {es} | |")
    by_seeds: dict[str, list[str]] = {}
    for p in shown:
        by_seeds.setdefault(_seed_list([r["seed"] for r in rows if r["policy"] == p]), []).append(f"`{p}`")
    note = f"{len(rows)} episodes in the rows; " + "; ".join(f"seeds {k}: {', '.join(v)}" for k, v in by_seeds.items())
    return "\n".join(lines) + "\n\n" + note + "."


#: the renderer of each table: rows -> Markdown
RENDERERS = {"table2": render_table2, "table3": render_table3}


def render_doc_table(which: str, directory: str | os.PathLike = "docs/results", policies: list[str] | None = None) -> tuple[Path, str, bool]:
    """Rewrite the generated block of ``DIRECTORY/WHICH.md`` (between ``<!-- WHICH:begin -->``
    and ``<!-- WHICH:end -->``) from ``DIRECTORY/WHICH_rows.json``, running nothing.

    ``which``: ``"table2"`` or ``"table3"``.  A missing document is created holding only the
    block; a document without the markers is a ``ValueError`` (nothing is written).  Returns
    the document's path, the rendered table and whether the file changed.
    """
    import json

    from .doc_blocks import markers, write_block

    directory = Path(directory)
    text = RENDERERS[which](json.loads((directory / f"{which}_rows.json").read_text()), policies)
    doc = directory / f"{which}.md"
    if not doc.exists():
        begin, end = markers(which)
        doc.write_text(f"{begin}\n{text}\n{end}\n")
        return doc, text, True
    return doc, text, write_block(doc, which, text)


def _reused(path: str | None, policies: list[str], key) -> tuple[list[dict], set]:
    """Rows of ``policies`` from an earlier run's rows file, and the job keys they cover."""
    if not path:
        return [], set()
    import json

    rows = [r for r in json.loads(Path(path).read_text()) if r["policy"] in policies]
    return rows, {key(r) for r in rows}


def table2(
    policies: list[str] = tuple(TRANSITION_POLICIES), repeats: int = 5, workers: int | None = None, out: str | None = None, reuse: str | None = None
) -> str:
    """Table II: convergence time of the 12 transitions, ``repeats`` seeded runs each.

    ``reuse``: a ``table2_rows.json`` of an earlier run; the runs it holds are not repeated.
    """
    names = list(SHAPES)
    pairs = [(a, b) for a, b in itertools.product(names, names) if a != b]
    key = lambda r: (r["policy"], r["start"], r["target"], r["seed"])  # noqa: E731
    old, done = _reused(reuse, list(policies), key)
    jobs = [(p, SHAPES[a], SHAPES[b], seed) for p in policies for a, b in pairs for seed in range(repeats)]
    jobs = [j for j in jobs if j not in done]
    old = [r for r in old if r["seed"] < repeats]
    t0 = time.perf_counter()
    with process_pool(workers or os.cpu_count() or 1) as pool:
        rows = old + list(pool.map(_job, jobs))
    wall = time.perf_counter() - t0
    table = render_table2(rows, list(policies))
    meta = (f"{len(jobs)} runs, {wall:.0f} s wall on {os.cpu_count()} cores ({platform.processor() or platform.machine()}), seeds 0-{repeats - 1}"
            + (f"; {len(old)} runs reused from {reuse}" if old else ""))
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        import json

        (Path(out) / "table2_rows.json").write_text(json.dumps(rows, indent=1))
    return table + "\n\n" + meta



def table3(
    policies: list[str] = TABLE3_POLICIES, episodes: int = 20, workers: int | None = None, out: str | None = None, reuse: str | None = None,
    backend: str = "local", ray_address: str | None = None,
) -> str:
    """Table III: ``corridor`` and ``obstacle_rich``, ``episodes`` seeded runs per method.

    ``reuse``: a ``table3_rows.json`` of an earlier run; a method found there keeps its rows
    (and its number of seeds, shown in the ``n`` column) and is not run again.  ``backend`` and
    ``ray_address``: where the episodes run (:func:`~deform_lab.evaluation.evaluate`).
    """
    from .evaluation import evaluate

    scenarios = ["corridor", "obstacle_rich"]
    key = lambda r: (r["policy"], r["scenario"], r["seed"])  # noqa: E731
    old, _ = _reused(reuse, list(policies), key)
    old = [r for r in old if r["scenario"] in scenarios]
    todo = [p for p in policies if not any(r["policy"] == p for r in old)]  # a reused method keeps its own seeds
    t0 = time.perf_counter()
    new = evaluate(todo, scenarios, range(episodes), workers=workers, backend=backend, ray_address=ray_address) if todo else []
    wall = time.perf_counter() - t0
    rows = sorted(old + new, key=lambda r: (list(policies).index(r["policy"]), r["scenario"], r["seed"]))
    if out:
        import json

        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "table3_rows.json").write_text(json.dumps(rows, indent=1, default=str))
    note = f"; {len(old)} reused from {reuse}" if old else ""
    return render_table3(rows, list(policies)) + f"\n\n{len(rows)} episodes ({len(new)} run now, seeds 0-{episodes - 1}, {wall:.0f} s wall on {os.cpu_count()} cores{note})"


def _record(policy: str, scenario: Any, seed: int, max_cycles: int | None = None, **options: Any):
    """Run one episode, sampling every 0.5 s: times, E_dist and E_sim against the own target, formation names."""
    env = parallel_env(scenario=scenario, num_robots=4, max_cycles=max_cycles)
    errors = FormationErrors(5)
    rollout(env, make_policy(policy, **options), seed, hooks=[errors])
    return env, errors.rec


BASELINE_FIGURE_POLICIES = ("park", "quan", "convex-region", "orca", "deform-no-reconfig", "deform-no-assign", "deform-no-refine")


def figures(out: str = "docs/results", baselines: bool = True) -> list[Path]:
    """Fig. 6 (e_sim during P1 -> P2, every method of Table II), Fig. 8 (trajectories in
    obstacle_rich), Fig. 9b (e_dist in the corridor with the formation switches marked) and,
    with ``baselines``, each baseline's corridor run (seed 0) in ``baselines/corridor_<key>.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from deform_env.rendering import plot_episode

    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    paths = []
    sc = _open_start("line")
    fig, ax = plt.subplots(figsize=(6, 3.2))
    for key in ("deform", "deform-released", "deform-no-assign", "park", "quan", "orca"):  # the others equal the expert here
        _, rec = _record(key, sc, 0, max_cycles=300, target_formation="triangle")
        ax.plot(rec["t"], rec["e_sim"], label=key)
    ax.axhline(0.02, color="0.5", ls=":", lw=1, label="threshold 0.02")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("e_sim (squared weights)")
    ax.set_title("Fig. 6: formation similarity error during P1 -> P2", fontsize=9)
    ax.legend(fontsize=8)
    paths.append(outdir / "fig6_esim_p1_p2.png")
    fig.savefig(paths[-1], dpi=120, bbox_inches="tight")
    plt.close(fig)

    env, _ = _record("deform", "obstacle_rich", 0)
    paths.append(plot_episode(env, outdir / "fig8_obstacle_rich.png", title="Fig. 8: DEFORM in obstacle_rich, seed 0"))

    env, rec = _record("deform", "corridor", 0)
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.plot(rec["t"], rec["e_dist"], color="tab:blue")
    for k in range(1, len(rec["t"])):
        if rec["formation"][k] != rec["formation"][k - 1]:
            ax.axvline(rec["t"][k], color="tab:red", ls="--", lw=0.8)
            ax.text(rec["t"][k], ax.get_ylim()[1] * 0.92, rec["formation"][k], fontsize=7, rotation=90, va="top")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("e_dist (m)")
    ax.set_title("Fig. 9b: formation distance error in the corridor (switches dashed)", fontsize=9)
    paths.append(outdir / "fig9b_edist_corridor.png")
    fig.savefig(paths[-1], dpi=120, bbox_inches="tight")
    plt.close(fig)
    if baselines:
        (outdir / "baselines").mkdir(exist_ok=True)
        for key in BASELINE_FIGURE_POLICIES:
            env, _ = _record(key, "corridor", 0)
            paths.append(plot_episode(env, outdir / "baselines" / f"corridor_{key}.png", title=f"{key} in the corridor, seed 0 ({env.steps * 0.1:.0f} s)"))
    return paths
