"""The DEFORM expert's robustness sweep: success, safety and compute over worlds, seeds and team
sizes, resumable, and its section of ``docs/results/robustness.md``.

Usage::

    python benchmarks/expert_robustness.py [--out DIR] [--reuse [--allow-stale]] [--only GROUP]
        [--policy KEY] [--scenario NAME] [--workers W] [--chunk-minutes M] [--report-only]
        [--doc PATH] [--seeds K] [--max-cycles C] [--batch B] [--table2 FILE]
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
import os
import signal
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from robustness_plan import (  # noqa: E402,F401  (the plan's names, used here and by the tests)
    BEGIN,
    DEFAULT_DOC,
    DEFAULT_OUT,
    END,
    GROUPS,
    PLANNED,
    POLICIES,
    ROOT,
    Cell,
    Group,
    _span,
    known_scenarios,
    latest_rows,
    plan,
    read_group,
    reusable,
    rows_path,
    sessions,
    start_session,
    wilson,
)
from robustness_report import (  # noqa: E402,F401
    ACCEPT,
    ACCEPT_BLOCK,
    DEFAULT_TABLE2,
    TABLE2_REFERENCE,
    acceptance,
    failure_cause,
    recovery_entries,
    report,
    summarise,
    table2_line,
    write_section,
)


class Refused(Exception):
    """The sweep would mix into rows files that already hold rows (without ``--reuse``)."""


def run_sweep(cells: list[Cell], out: Path, workers: int | None, reuse: bool, allow_stale: bool, chunk_minutes: float | None, batch: int | None) -> str:
    """Run the missing episodes of ``cells``; ``"done"``, ``"chunk"`` (budget reached) or raises
    KeyboardInterrupt.  Every finished episode is on disk as soon as it ends."""
    from tqdm import tqdm

    from deform_env.parallel import default_workers
    from deform_env.provenance import code_version, row_stamp, stamp_label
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
        other = Counter(stamp_label(r) for r in latest.values() if not reusable(r, False))
        if other and not allow_stale:
            print(f"note: {rows_path(out, g)} holds rows of other code (" + ", ".join(f"{n} of {v}" for v, n in other.items())
                  + f"); the running code is {stamp_label(row_stamp())}: those rows are not reused, their episodes run again (--allow-stale reuses them)", flush=True)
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
                            progress=sys.stderr.isatty(), rows_file=rows_path(out, c.group), resume=True, allow_stale=allow_stale,
                            session=False)
            per_episode[c.group.name] = (time.monotonic() - tb) / max(1, len(seeds))
            bar.update(len(seeds))
            ok = sum(bool(r.get("success")) for r in rows if r["seed"] in seeds)
            tqdm.write(f"[{c.group.name}] {c.policy} on {c.scenario} (N = {c.group.num_robots}), seeds {_span(seeds)}: "
                       f"{ok} of {len(seeds)} succeeded; {(time.monotonic() - t0) / 60:.1f} min elapsed")
    finally:
        bar.close()
    return "done"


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
    ap.add_argument("--table2", default=None, help="Table II's rows (a table2_rows.json) for the acceptance block's convergence line (default: "
                    "docs/results/table2_rows.json with the default rows directory, none with another --out)")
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
        table2 = Path(a.table2) if a.table2 else (DEFAULT_TABLE2 if out == DEFAULT_OUT else None)
        write_block(doc, ACCEPT_BLOCK, acceptance(out, cells, table2))
    print(f"wrote the section of {doc}", flush=True)
    return 130 if status == "interrupted" else 0


if __name__ == "__main__":
    sys.exit(main())
