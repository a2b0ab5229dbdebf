"""The failure tracer: :func:`deform_lab.diagnose.failure_cause` names the cause of the stall that
lasts to the end, and ``benchmarks/trace_failures.py`` replays every failed sweep row once,
checks the replay against the row, and reports the causes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from deform_lab.diagnose import CAUSES, Stall, failure_cause

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "trace_failures.py"


def _lag(avoid: float = 0.0, moved: float = 2.0, blocked: float = 0.0) -> dict:
    modes = {"avoidance": avoid, "formation": 1.0 - avoid} if avoid else {"formation": 1.0}
    return {"distance": 2.0, "clearance": 0.2, "moved": moved, "blocked": blocked, "modes": modes}


def test_the_cause_is_that_of_the_stall_lasting_to_the_end():
    end = 400.0

    def cause(laggards: dict, start: float = 100.0, stop: float = end) -> tuple:
        c, st, robot = failure_cause([Stall(start, stop, 0.1, laggards)], end)
        return c, robot

    assert cause({0: _lag(moved=3.0), 2: _lag(avoid=0.95, moved=0.1)}) == ("held in avoidance", 2)
    assert cause({1: _lag(avoid=0.9, moved=0.0, blocked=1.0)}) == ("held in avoidance", 1)  # held comes first
    # moving in avoidance mode is not being held
    assert cause({1: _lag(avoid=0.95, moved=1.5, blocked=0.9)}) == ("slot behind an obstacle", 1)
    assert cause({3: _lag(moved=0.2)}) == ("robot stuck", 3)
    assert cause({0: _lag(moved=1.0)}) == ("moving without progress", None)
    assert cause({}) == ("formation stands", None)
    assert cause({0: _lag(moved=0.1)}, stop=300.0) == ("slow", None)  # progress resumed before the end
    assert failure_cause([], end)[0] == "slow"
    assert {cause({2: _lag(avoid=0.95, moved=0.1)})[0], cause({})[0], "slow"} <= set(CAUSES)


def _rows(tmp_path: Path) -> Path:
    from deform_lab.evaluation import evaluate

    out = tmp_path / "sweep"
    # 4 s of corridor: the path follower cannot reach the goal, a failed row
    evaluate(["path-follower"], ["corridor"], [0], num_robots=4, workers=1, max_cycles=40, progress=False,
             rows_file=out / "paper_worlds" / "rows.jsonl")
    return out


@pytest.mark.slow
def test_every_failed_row_is_traced_once_and_checked_against_its_replay(tmp_path):
    out = _rows(tmp_path)
    doc = tmp_path / "doc.md"
    doc.write_text("# t\n\n<!-- failure-traces:begin -->\nPLACEHOLDER\n<!-- failure-traces:end -->\n\nkept\n")
    cmd = [sys.executable, str(SCRIPT), "--out", str(out), "--workers", "1", "--doc", str(doc)]
    first = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=600).stdout
    assert "tracing 1 failed episodes" in first
    lines = [json.loads(x) for x in (out / "paper_worlds" / "traces.jsonl").read_text().splitlines()]
    traces = [t for t in lines if "provenance" not in t]
    assert len(traces) == 1 and traces[0]["replay_matches"], traces
    assert traces[0]["cause"] == "slow" and traces[0]["replay"]["steps"] == 40 and traces[0]["row_code_version"]
    text = doc.read_text()
    assert "PLACEHOLDER" not in text and text.endswith("kept\n") and "| `path-follower` | corridor | 4 | 1 | 1 | slow 1 (seed 0) | none |" in text
    assert "Traced so far: 1 of 1 failures: slow 1. Replays that differ from their row: 0." in text
    again = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=600).stdout
    assert "tracing" not in again  # resumable: nothing left to trace
    assert len((out / "paper_worlds" / "traces.jsonl").read_text().splitlines()) == len(lines)


@pytest.mark.slow
def test_a_replay_that_differs_from_its_row_is_reported(tmp_path):
    out = _rows(tmp_path)
    path = out / "paper_worlds" / "rows.jsonl"
    rows = [json.loads(x) for x in path.read_text().splitlines()]
    for r in rows:
        if "steps" in r:
            r["min_pair_distance"] += 0.01  # not the episode the replay gives
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    res = subprocess.run([sys.executable, str(SCRIPT), "--out", str(out), "--workers", "1"], capture_output=True, text=True, check=True, timeout=600).stdout
    assert "(the replay differs from the row)" in res and "| slow 1 (seed 0) | 0 |" in res
    bad = subprocess.run([sys.executable, str(SCRIPT), "--out", str(out), "--limit", "-1"], capture_output=True, text=True, timeout=600)
    assert bad.returncode == 2 and "--limit" in bad.stderr


def test_the_committed_block_is_what_the_committed_traces_render_to():
    import importlib.util

    from deform_lab.doc_blocks import read_block

    spec = importlib.util.spec_from_file_location("trace_failures", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    rendered = mod.report(mod.sweep.DEFAULT_OUT, list(mod.sweep.GROUPS))
    assert read_block(mod.sweep.DEFAULT_DOC, mod.BLOCK) == rendered.strip("\n"), "run `python benchmarks/trace_failures.py --report-only`"
