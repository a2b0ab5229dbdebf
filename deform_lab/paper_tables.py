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

**Resumable sweeps of stamped rows.**  Every row carries the ``code_version``, ``row_schema`` and ``numerics``
(:func:`deform_env.provenance.row_stamp`) that made it.  With ``--out DIR`` each finished run is appended
at once to ``DIR/table2_rows.jsonl`` / ``DIR/table3_rows.jsonl`` (a
:class:`~deform_lab.evaluation.RowsFile`; a provenance line first per session that runs
anything); ``--resume`` runs only the runs the file lacks for the running code version and row
schema, and ``--allow-stale`` also reuses rows of other versions (marked ``stale``; the rendered
table's footnote counts them by version).  Ctrl-C leaves every finished run on disk.  After the
sweep ``DIR/table2_rows.json`` / ``table3_rows.json`` hold the plan's rows (the file's last row
per run), which the render functions and the documents use.  ``--reuse FILE.json`` (deprecated,
for one release) refuses rows of another code version unless ``--allow-stale``.
"""

from __future__ import annotations

import itertools
import json
import os
import platform
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from deform_env import parallel_env
from deform_env.metrics import convergence_time, formation_distance_error, similarity_error
from deform_env.parallel import WorkerLost, default_workers, iter_parallel
from deform_env.provenance import is_current, provenance, row_stamp, stamp_label
from deform_env.registry import make_policy
from deform_env.rollout import rollout
from deform_env.scenarios import builtin_scenario

from .evaluation import RowsFile
from .paper_data import PAPER_TABLE2, PAPER_TABLE3, SHAPES, TABLE2_LABELS, TABLE2_SHOWN, TABLE3_LABELS, TABLE3_POLICIES, TRANSITION_POLICIES

__all__ = [
    "TRANSITION_POLICIES", "TABLE3_POLICIES", "TABLE2_SHOWN", "TABLE2_LABELS", "TABLE3_LABELS", "run_transition", "table2", "table3",
    "render_table2", "render_table3", "render_doc_table", "PAPER_TABLE2", "PAPER_TABLE3",
]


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
        **row_stamp(),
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
    return "\n".join(lines) + "\n\n" + note + "." + _stale_note(rows)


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
    return "\n".join(lines) + "\n\n" + note + "." + _stale_note(rows)


#: the renderer of each table: rows -> Markdown
RENDERERS = {"table2": render_table2, "table3": render_table3}


def render_doc_table(which: str, directory: str | os.PathLike = "docs/results", policies: list[str] | None = None) -> tuple[Path, str, bool]:
    """Rewrite the generated block of ``DIRECTORY/WHICH.md`` (between ``<!-- WHICH:begin -->``
    and ``<!-- WHICH:end -->``) from ``DIRECTORY/WHICH_rows.json``, running nothing.

    ``which``: ``"table2"`` or ``"table3"``.  A document with ``<!-- WHICH-findings:begin -->``
    / ``end`` markers also gets the figures its discussion quotes
    (:mod:`deform_lab.paper_findings`).  A missing document is created holding only the
    block; a document without the markers is a ``ValueError`` (nothing is written).  Returns
    the document's path, the rendered table and whether the file changed.
    """
    from .doc_blocks import markers, write_block
    from .paper_findings import FINDINGS

    directory = Path(directory)
    rows = json.loads((directory / f"{which}_rows.json").read_text())
    text = RENDERERS[which](rows, policies)
    doc = directory / f"{which}.md"
    if not doc.exists():
        begin, end = markers(which)
        doc.write_text(f"{begin}\n{text}\n{end}\n")
        return doc, text, True
    changed = write_block(doc, which, text)
    if markers(f"{which}-findings")[0] in doc.read_text():  # the figures its discussion quotes
        changed = write_block(doc, f"{which}-findings", FINDINGS[which](rows)) or changed
    return doc, text, changed


#: the sweeps' rows files in ``--out DIR``: every finished run appended at once (JSON lines)
TABLE2_ROWS, TABLE3_ROWS = "table2_rows.jsonl", "table3_rows.jsonl"

def transition_key(row: dict[str, Any]) -> tuple:
    """What identifies a Table II run: policy, start shape, target shape and seed."""
    return (row["policy"], row["start"], row["target"], int(row["seed"]))


def _current(row: dict[str, Any]) -> bool:
    """Whether ``row`` was made by the running code version, row schema and BLAS kernel."""
    return is_current(row)


def _versions(rows: list[dict[str, Any]]) -> str:
    """``"0.4.0+gabc (row schema 3): 12, no code version: 3"``: how many of ``rows`` each code version made."""
    return ", ".join(f"{v}: {n}" for v, n in Counter(stamp_label(r) for r in rows).most_common())


def _stale_note(rows: list[dict[str, Any]]) -> str:
    """The footnote of a table some of whose rows were reused from other code versions (their
    ``stale`` mark, set by ``--allow-stale``); empty when there are none."""
    stale = [r for r in rows if r.get("stale")]
    if not stale:
        return ""
    return f"\n\n{len(stale)} of {len(rows)} rows from other code versions (reused with --allow-stale): {_versions(stale)}."


def _reused(path: str | None, policies: list[str], allow_stale: bool, keep=lambda r: True) -> list[dict]:
    """Rows of ``policies`` (and ``keep``) from an earlier run's rows JSON (``--reuse``, kept for
    one release; ``--out DIR --resume`` replaces it).

    Raises:
        ValueError: some of them were made by another code version or row schema (a row
            without a ``code_version`` counts as another version) and not ``allow_stale``;
            with it they are reused, marked ``stale``.
    """
    if not path:
        return []
    rows = [r for r in json.loads(Path(path).read_text()) if r["policy"] in policies and keep(r)]
    other = [r for r in rows if not _current(r)]
    if other and not allow_stale:
        raise ValueError(
            f"--reuse {path}: {len(other)} of the {len(rows)} rows to reuse were made by other code ({_versions(other)}; a row without "
            f"a code_version counts as another version), the running code is {stamp_label(row_stamp())}, so they are "
            "not reused. Run without --reuse (--out DIR --resume completes a sweep from DIR's rows file), or pass --allow-stale "
            "to reuse them (the table marks them)")
    return [{k: v for k, v in r.items() if k != "stale"} if _current(r) else {**r, "stale": True} for r in rows]


def _open_rows(out: str | os.PathLike | None, name: str, resume: bool) -> tuple[RowsFile | None, list[dict]]:
    """The sweep's rows file ``OUT/NAME`` and the rows it holds (``(None, [])`` without ``out``).

    Raises:
        ValueError: ``resume`` without ``out``, or the file holds rows and not ``resume``.
    """
    if out is None:
        if resume:
            raise ValueError(f"--resume needs --out DIR (the sweep's rows are in DIR/{name})")
        return None, []
    store = RowsFile(Path(out) / name)
    _, rows = store.read()
    if rows and not resume:
        raise ValueError(f"{store.path} already holds {len(rows)} rows: complete the sweep with --resume, or remove the file")
    return store, rows


def _latest(rows: list[dict], key, wanted: set, allow_stale: bool) -> tuple[dict[tuple, dict], int]:
    """Per run of ``wanted``: its last row of the running code version, else (``allow_stale``)
    its last row, marked ``stale``; and how many runs have rows of other versions only (not
    reused without ``allow_stale``: they run again).  Rows of a lost worker never count."""
    current: dict[tuple, dict] = {}
    other: dict[tuple, dict] = {}
    for r in rows:
        try:
            k = key(r)
        except (KeyError, TypeError, ValueError):
            continue
        if k not in wanted or (not r.get("ok", True) and str(r.get("error", "")).startswith("WorkerLost")):
            continue
        if _current(r):
            current[k] = {f: v for f, v in r.items() if f != "stale"}
        else:
            other[k] = {**r, "stale": True}
    if allow_stale:
        return {**other, **current}, 0
    return current, len(set(other) - set(current))


def _write_json(path: Path, rows: list[dict], **options: Any) -> None:
    """``rows`` as a JSON list, through a temporary file (a killed run never leaves half a file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(rows, indent=1, **options))
    tmp.replace(path)


def table2(
    policies: list[str] = tuple(TRANSITION_POLICIES), repeats: int = 5, workers: int | None = None, out: str | None = None, reuse: str | None = None,
    resume: bool = False, allow_stale: bool = False, transitions: list[tuple[str, str]] | None = None, progress: bool = False,
    backend: str = "local", ray_address: str | None = None,
) -> str:
    """Table II: convergence time of the 12 transitions, ``repeats`` seeded runs each.

    Args:
        out: a directory: every finished run is appended at once to ``OUT/table2_rows.jsonl``
            (a provenance line first per session that runs anything); after the sweep
            ``OUT/table2_rows.json`` holds the plan's rows (the file's last row per run), which
            :func:`render_doc_table` reads.
        resume: run only the runs ``OUT/table2_rows.jsonl`` lacks for the running code version
            and row schema.
        allow_stale: also reuse rows of other versions (marked ``stale``; the table says so).
        reuse: (deprecated, for one release) a ``table2_rows.json`` of an earlier run; the runs
            it holds are not repeated.  Rows of another code version are refused (ValueError)
            unless ``allow_stale``.
        transitions: ``(start, target)`` pairs of shape codes (``("P1", "P2")``; default all 12).
        progress: a progress bar.
        backend, ray_address: ``"ray"`` runs each transition as a Ray task
            (:mod:`deform_lab.ray_backend`; ``ray_address`` as in :func:`~deform_lab.evaluation.evaluate`).

    Raises:
        ValueError: see ``resume`` and ``reuse``; the rows file holds rows and not ``resume``;
            an unknown ``backend``.
        RuntimeError: a worker process died; the finished runs are on disk (``--resume``).
        KeyboardInterrupt: Ctrl-C; every finished run is on disk.
    """
    names = list(SHAPES)
    pairs = list(transitions) if transitions is not None else [(a, b) for a, b in itertools.product(names, names) if a != b]
    plan = [(p, SHAPES[a], SHAPES[b], seed) for p in policies for a, b in pairs for seed in range(repeats)]
    wanted = set(plan)
    old = {transition_key(r): r for r in _reused(reuse, list(policies), allow_stale, keep=lambda r: transition_key(r) in wanted)}
    store, on_disk = _open_rows(out, TABLE2_ROWS, resume)
    kept, skipped = _latest(on_disk, transition_key, wanted - set(old), allow_stale)
    jobs = [j for j in plan if j not in old and j not in kept]
    if store is not None and jobs:
        store.start_session({**provenance(default_workers(len(jobs), workers)), "sweep": "table2"})
    t0 = time.perf_counter()
    new, lost = [], []
    if backend not in ("local", "ray"):
        raise ValueError(f"backend must be 'local' or 'ray', got {backend!r}")
    if backend == "ray":
        from .ray_backend import iter_ray

        results = iter_ray(_job, jobs, address=ray_address, num_cpus=workers, progress=progress, desc="runs")
    else:
        results = iter_parallel(_job, jobs, workers, progress=progress, desc="runs")
    for job, r in results:
        if isinstance(r, WorkerLost):
            lost.append(job)
            continue
        new.append(r)
        if store is not None:
            store.append(r)
    wall = time.perf_counter() - t0
    if lost:
        where = f"the {len(new)} finished ones are in {store.path}: run again with --resume" if store is not None else "run again"
        raise RuntimeError(f"{len(lost)} of {len(jobs)} runs lost their worker process (first: {lost[0]}); {where}")
    if store is not None:  # the file's last row per run: what a resumed sweep ends with too
        kept, _ = _latest(store.read()[1], transition_key, wanted - set(old), allow_stale)
        rows = [*old.values(), *kept.values()]
    else:
        rows = [*old.values(), *new]
    order = {j: i for i, j in enumerate(plan)}
    rows.sort(key=lambda r: order[transition_key(r)])
    table = render_table2(rows, list(policies))
    meta = f"{len(new)} runs now, {wall:.0f} s wall on {os.cpu_count()} cores ({platform.processor() or platform.machine()}), seeds 0-{repeats - 1}"
    if store is not None and len(rows) - len(old) > len(new):
        meta += f"; {len(rows) - len(old) - len(new)} runs from {store.path} (--resume)"
    if skipped:
        meta += f"; {skipped} runs whose rows there were made by other code versions ran again"
    if old:
        meta += f"; {len(old)} runs reused from {reuse}"
    if out:
        _write_json(Path(out) / "table2_rows.json", rows)
    return table + "\n\n" + meta


def table3(
    policies: list[str] = TABLE3_POLICIES, episodes: int = 20, workers: int | None = None, out: str | None = None, reuse: str | None = None,
    backend: str = "local", ray_address: str | None = None, resume: bool = False, allow_stale: bool = False, max_cycles: int | None = None,
) -> str:
    """Table III: ``corridor`` and ``obstacle_rich``, ``episodes`` seeded runs per method.

    ``out``, ``resume`` and ``allow_stale`` as for :func:`table2`, with ``OUT/table3_rows.jsonl``
    (the episodes go through :func:`~deform_lab.evaluation.evaluate` with ``rows_file=``) and
    ``OUT/table3_rows.json``.  ``reuse`` (deprecated, for one release): a ``table3_rows.json``
    of an earlier run; a method found there keeps its rows (and its number of seeds, shown in
    the ``n`` column) and is not run again; rows of another code version are refused unless
    ``allow_stale``.  ``backend`` and ``ray_address``: where the episodes run (:func:`evaluate`).
    ``max_cycles``: an episode cap (smoke tests; None: the scenarios' own).
    """
    from .evaluation import episode_key, evaluate

    scenarios = ["corridor", "obstacle_rich"]
    old = _reused(reuse, list(policies), allow_stale, keep=lambda r: r["scenario"] in scenarios)
    todo = [p for p in policies if not any(r["policy"] == p for r in old)]  # a reused method keeps its own seeds
    wanted = {episode_key({"policy": p, "scenario": s, "seed": k, "num_robots": 4, "max_cycles": max_cycles}) for p in todo for s in scenarios for k in range(episodes)}
    store, on_disk = _open_rows(out, TABLE3_ROWS, resume)
    kept, skipped = _latest(on_disk, episode_key, wanted, allow_stale)
    missing = len(wanted) - len(kept)
    if store is not None and missing:
        store.start_session({**provenance(default_workers(missing, workers)), "sweep": "table3",
                             "backend": backend if backend == "local" or ray_address is None else f"ray {ray_address}"})
    t0 = time.perf_counter()
    new = evaluate(todo, scenarios, range(episodes), workers=workers, max_cycles=max_cycles, rows_file=store.path if store else None, session=False,
                   resume=resume, allow_stale=allow_stale, backend=backend, ray_address=ray_address) if todo else []
    wall = time.perf_counter() - t0
    if store is not None:  # the file's last row per episode: what a resumed sweep ends with too
        new = list(_latest(store.read()[1], episode_key, wanted, allow_stale)[0].values())
    rows = sorted(old + new, key=lambda r: (list(policies).index(r["policy"]), r["scenario"], r["seed"]))
    if out:
        _write_json(Path(out) / "table3_rows.json", rows, default=str)
    note = f"; {len(kept)} from {store.path} (--resume)" if kept else ""
    note += f"; {skipped} episodes whose rows there were made by other code versions ran again" if skipped else ""
    note += f"; {len(old)} reused from {reuse}" if old else ""
    return (render_table3(rows, list(policies)) + f"\n\n{len(rows)} episodes ({len(new) - len(kept) if store else len(new)} run now, seeds 0-{episodes - 1}, "
            f"{wall:.0f} s wall on {os.cpu_count()} cores{note})")
