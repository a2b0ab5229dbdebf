"""benchmarks/expert_robustness.py: the Wilson interval, the report built from rows on disk, the
Markdown section between the markers, and (slow) a tiny sweep interrupted and resumed."""

import importlib.util
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from deform_env.provenance import ROW_SCHEMA, code_version, numerics, provenance
from deform_lab.evaluation import RowsFile

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "expert_robustness.py"


def _load():
    spec = importlib.util.spec_from_file_location("expert_robustness", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


rb = _load()


def test_wilson_matches_a_known_value():
    lo, hi = rb.wilson(18, 20)
    assert lo == pytest.approx(0.6990, abs=5e-4) and hi == pytest.approx(0.9721, abs=5e-4)
    lo, hi = rb.wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=5e-4)
    assert rb.wilson(10, 10)[1] == pytest.approx(1.0) and all(math.isnan(v) for v in rb.wilson(0, 0))


def _row(policy, scenario, seed, n=4, version=None, **kw):
    r = {"policy": policy, "scenario": scenario, "seed": seed, "num_robots": n, "max_cycles": None, "code_version": version or code_version(),
         "row_schema": ROW_SCHEMA, "numerics": numerics(), "ok": True, "error": "", "success": True, "reached_goal": True, "truncated": False, "time": 60.0,
         "collisions": 0, "robot_robot_collisions": 0, "robot_obstacle_collisions": 0, "min_robot_clearance": 0.2, "min_obstacle_clearance": 0.1,
         "time_below_d_safe": 1.0, "policy_ms_mean": 9.0, "policy_ms_p95": 12.0}
    r.update(kw)
    return r


def _write(out, group, rows):
    store = RowsFile(out / group / "rows.jsonl")
    store.start(provenance(1))
    for r in rows:
        store.append(r)


def test_the_report_comes_from_the_rows_and_flags_mixed_versions(tmp_path):
    cells = rb.plan(seeds=3)
    _write(tmp_path, "paper_worlds", [
        _row("deform", "corridor", 0, time=50.0, min_robot_clearance=0.15),
        _row("deform", "corridor", 1, success=False, reached_goal=True, collisions=2, robot_robot_collisions=1, robot_obstacle_collisions=1,
             min_robot_clearance=-0.01),
        _row("deform", "corridor", 2, success=False, reached_goal=False, truncated=True, time=400.0, version="0.0.1+gdeadbeef"),
        _row("deform", "maze", 0, ok=False, success=False, error="RuntimeError: boom"),
        _row("deform", "maze", 0, ok=False, success=False, error="RuntimeError: boom again"),  # a later row of the same episode wins
        _row("deform", "maze", 7),  # outside the plan (seeds 0-2)
    ])
    text = rb.report(tmp_path, cells)
    assert "MIXED CODE VERSIONS" in text and "`0.0.1+gdeadbeef` 1" in text
    line = next(ln for ln in text.splitlines() if ln.startswith("| `deform` | corridor | 4 |"))
    assert "3 / 3 ⚠" in line and "| 1 | 33 [" in line and "50.0 ± 0.0 (1)" in line and "-0.010 / 0.113" in line and "1; 2 (1 / 1)" in line
    assert "seed 1 collision (1 robot-robot, 1 robot-obstacle); seed 2 truncated at 400.0 s" in text
    assert "seed 0 error: RuntimeError: boom again" in text
    assert "1 older rows of episodes run again later, 1 rows of episodes outside this plan" in text
    assert "recovery-mode entries" not in text.split("| policy |")[1].splitlines()[0] and "Recovery-mode entries: n/a" in text
    assert "surface to surface" in text and "Episodes done: **4 of" in text and "`paper_worlds`: 1 session from" in text


def test_the_recovery_column_appears_when_some_row_has_the_field(tmp_path):
    _write(tmp_path, "paper_worlds", [_row("deform", "corridor", 0, recovery_entries=3), _row("deform", "corridor", 1)])
    text = rb.report(tmp_path, rb.plan(seeds=2))
    assert "recovery-mode entries: mean / max" in text
    line = next(ln for ln in text.splitlines() if ln.startswith("| `deform` | corridor | 4 |"))
    assert "3.0 / 3 (1)" in line
    assert "| `deform` | maze | 4 | 0 / 2 |" in text


def test_the_section_goes_between_the_markers_and_the_rest_is_kept(tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text("# Title\n\nStatus: something.\n")
    rb.write_section(doc, "first")
    assert doc.read_text() == f"# Title\n\nStatus: something.\n\n{rb.BEGIN}\nfirst\n{rb.END}\n"
    doc.write_text(doc.read_text() + "\n## Later\n\ntext kept\n")
    rb.write_section(doc, "second\n")
    assert doc.read_text() == f"# Title\n\nStatus: something.\n\n{rb.BEGIN}\nsecond\n{rb.END}\n\n## Later\n\ntext kept\n"


def _sweep(out, *extra):
    return subprocess.Popen([sys.executable, str(SCRIPT), "--out", str(out), "--only", "paper_worlds", "--scenario", "corridor", "--policy", "deform",
                             "--seeds", "4", "--max-cycles", "60", "--workers", "1", "--batch", "1", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _keys(path):
    return [(r["policy"], r["seed"]) for r in RowsFile(path).read()[1]]


@pytest.mark.slow
def test_a_tiny_sweep_interrupted_and_resumed(tmp_path):
    out = tmp_path / "sweep"
    rows = out / "paper_worlds" / "rows.jsonl"
    proc = _sweep(out)
    deadline = time.time() + 240
    while time.time() < deadline and len(_keys(rows)) < 1 and proc.poll() is None:
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGINT)
    assert proc.wait(timeout=60) == 130, proc.stderr.read()[-2000:]
    before = _keys(rows)
    assert 1 <= len(before) < 4
    refused = _sweep(out)
    assert refused.wait(timeout=120) == 2 and "--reuse" in refused.stderr.read()
    resumed = _sweep(out, "--reuse")
    stdout, stderr = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, stderr[-2000:]
    after = _keys(rows)
    assert after[: len(before)] == before and sorted(after) == [("deform", k) for k in range(4)]  # nothing run twice
    section = (out / "robustness.md").read_text()
    assert rb.BEGIN in section and "| `deform` | corridor | 4 | 4 / 4 |" in section and "seed 0 truncated at 6.0 s" in section
    assert "Episodes capped at 60 steps" in stdout
    again = subprocess.run([sys.executable, str(SCRIPT), "--out", str(out), "--seeds", "4", "--max-cycles", "60", "--report-only"], capture_output=True, text=True, timeout=120)
    assert again.returncode == 0 and _keys(rows) == after
    assert json.loads(rows.read_text().splitlines()[0])["provenance"]["code_version"]
    assert len(rb.sessions(out, rb.GROUPS[0])) == 2  # the interrupted and the resumed run; the refused one wrote nothing


def test_a_world_the_env_does_not_know_is_skipped_with_a_note(tmp_path, monkeypatch, capsys):
    for mod in (rb, sys.modules["robustness_report"]):  # the sweep's and the report's lookup
        monkeypatch.setattr(mod, "known_scenarios", lambda: {"corridor", "random_corridor"})
    cells = [c for c in rb.plan(seeds=1) if c.scenario == "random_funnel"]
    assert rb.run_sweep(cells, tmp_path, 1, reuse=False, allow_stale=False, chunk_minutes=None, batch=None) == "done"
    assert "'random_funnel' is not known to this code version" in capsys.readouterr().out
    assert not (tmp_path / "generated" / "rows.jsonl").exists()
    _write(tmp_path, "paper_worlds", [_row("deform", "corridor", 0)])
    text = rb.report(tmp_path, rb.plan(seeds=1))
    assert "| `deform` | random_funnel | 4 | 0 / 1 (not run: unknown scenario) |" in text
    assert "`random_funnel`" in next(ln for ln in text.splitlines() if ln.startswith("Not run:"))


def test_the_committed_section_is_what_the_committed_rows_render_to():
    """docs/results/robustness.md between the sweep markers is generated: a hand edit of a cell,
    or rows committed without re-rendering, fails here."""
    text = rb.DEFAULT_DOC.read_text()
    i, j = text.find(rb.BEGIN), text.find(rb.END)
    assert 0 <= i < j, "the sweep markers are missing from docs/results/robustness.md"
    committed = text[i + len(rb.BEGIN) : j].strip()
    rendered = rb.report(rb.DEFAULT_OUT, rb.plan(), rb.DEFAULT_DOC.parent).strip()

    def rows_only(t: str) -> str:  # the line naming the code that rendered the report changes with every code commit
        return "\n".join(ln for ln in t.splitlines() if ln.strip() and not ln.startswith("The code that wrote this report is"))

    assert rows_only(committed) == rows_only(rendered), "docs/results/robustness.md is not what its rows render to: run `python benchmarks/expert_robustness.py --report-only`"


def test_the_acceptance_block_says_met_only_when_every_line_holds(tmp_path):
    cells = [c for c in rb.plan(seeds=2) if c.group.name == "paper_worlds"]
    good = [_row("deform", s, k, min_pair_distance=0.32, min_pair_distance_settled=0.32) for s in ("corridor", "obstacle_rich", "narrowing", "maze") for k in (0, 1)]
    _write(tmp_path, "paper_worlds", good)
    text = rb.acceptance(tmp_path, cells)
    assert "8 of 8 episodes done" in text and "**met**" in text and "not met" not in text, text
    bad = tmp_path / "bad"
    _write(bad, "paper_worlds", good[:-1] + [_row("deform", "maze", 1, min_pair_distance=0.25, min_pair_distance_settled=0.29)])
    text = rb.acceptance(bad, cells)
    assert "zero contacts and no pair closer than d_safe = 0.3 m after the first 2 s, in every episode done: not met" in text
    worse = tmp_path / "worse"
    _write(worse, "paper_worlds", good[:-1] + [_row("deform", "maze", 1, success=False, reached_goal=False, truncated=True)])
    assert "on each world of the paper's worlds: not met" in rb.acceptance(worse, cells)
    assert "on each world of the paper's worlds: not all run yet" in rb.acceptance(tmp_path, [c for c in rb.plan(seeds=3) if c.group.name == "paper_worlds"])


def test_the_committed_acceptance_block_is_what_the_rows_render_to():
    from deform_lab.doc_blocks import read_block

    assert read_block(rb.DEFAULT_DOC, rb.ACCEPT_BLOCK) == rb.acceptance(rb.DEFAULT_OUT, rb.plan(), rb.DEFAULT_TABLE2).strip("\n"), \
        "run `python benchmarks/expert_robustness.py --report-only`"


def test_the_table2_line_is_met_only_within_10_percent(tmp_path):
    import json

    def rows(t):
        return [{"policy": "deform", "start": a, "target": b, "seed": 0, "t_conv_dist": t * ref, "code_version": "v"}
                for (a, b), ref in rb.TABLE2_REFERENCE.items()]

    (tmp_path / "ok.json").write_text(json.dumps(rows(1.1)))
    (tmp_path / "slow.json").write_text(json.dumps(rows(1.11)))
    assert rb.table2_line(tmp_path / "ok.json").endswith("**met**.")
    assert rb.table2_line(tmp_path / "slow.json").endswith("not met.")
    assert rb.table2_line(tmp_path / "missing.json") is None


def test_the_sessions_named_are_those_of_the_counted_rows(tmp_path):
    """A session whose episodes were all run again later made none of the figures: the report
    does not name its machine."""
    store = RowsFile(tmp_path / "paper_worlds" / "rows.jsonl")
    store.start(provenance(1) | {"cpu": "Old CPU"})
    store.append(_row("deform", "corridor", 0, version="0.0.1+gold"))
    store.start_session(provenance(2) | {"cpu": "New CPU"})
    store.append(_row("deform", "corridor", 0))
    store.append(_row("deform", "corridor", 1))
    group = rb.GROUPS[0]
    assert [p["cpu"] for p in rb.sessions(tmp_path, group)] == ["Old CPU", "New CPU"]
    text = rb.report(tmp_path, rb.plan(seeds=2))
    line = next(ln for ln in text.splitlines() if ln.startswith("`paper_worlds`:"))
    assert "1 session " in line and "New CPU" in line and "Old CPU" not in line


def test_report_only_with_another_rows_directory_takes_its_table2_rows_from_the_flag(tmp_path):
    """``--out DIR --table2 FILE``: the acceptance block of DIR's report has Table II's line
    from FILE (without the flag, a rows directory other than the default has none)."""
    import json

    good = [_row("deform", s, k, min_pair_distance=0.32, min_pair_distance_settled=0.32) for s in ("corridor", "obstacle_rich", "narrowing", "maze") for k in (0, 1)]
    _write(tmp_path, "paper_worlds", good)
    rows = [{"policy": "deform", "start": a, "target": b, "seed": 0, "t_conv_dist": ref, "code_version": "v"} for (a, b), ref in rb.TABLE2_REFERENCE.items()]
    (tmp_path / "t2.json").write_text(json.dumps(rows))
    doc = tmp_path / "robustness.md"
    doc.write_text("# r\n\n<!-- sweep-acceptance:begin -->\n<!-- sweep-acceptance:end -->\n")
    args = ["--out", str(tmp_path), "--report-only", "--seeds", "2", "--only", "paper_worlds", "--policy", "deform"]
    assert rb.main(args) == 0
    assert "Table II's DEFORM convergence times" not in doc.read_text()
    assert rb.main([*args, "--table2", str(tmp_path / "t2.json")]) == 0
    line = next(x for x in doc.read_text().splitlines() if "Table II's DEFORM convergence times" in x)
    assert "`t2.json`, code version `v`" in line and line.endswith("**met**."), line


def test_the_sweep_of_expert_0_5_0_is_what_its_rows_render_to():
    """docs/results/robustness/sweep_0.5.0/robustness.md (the sweep of the fatrop expert, its
    own rows directory): its sweep section and acceptance block are what its rows render to,
    the acceptance with Table II's rows of the same version."""
    from deform_lab.doc_blocks import read_block

    out = rb.ROOT / "docs" / "results" / "robustness" / "sweep_0.5.0"
    doc = out / "robustness.md"
    text = doc.read_text()
    i, j = text.find(rb.BEGIN), text.find(rb.END)
    if i < 0:
        pytest.skip("the sweep of expert 0.5.0 has no report yet")
    rendered = rb.report(out, rb.plan(), out).strip()

    def rows_only(t: str) -> str:
        return "\n".join(ln for ln in t.splitlines() if ln.strip() and not ln.startswith("The code that wrote this report is"))

    assert rows_only(text[i + len(rb.BEGIN) : j].strip()) == rows_only(rendered), "run the command in the file's header"
    table2 = rb.ROOT / "docs" / "results" / "pending_0.5.0" / "table2_rows.json"
    assert read_block(doc, rb.ACCEPT_BLOCK) == rb.acceptance(out, rb.plan(), table2).strip("\n")
