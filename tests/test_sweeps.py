"""Sweeps never lose finished work: rows are on disk as episodes finish, and a resumed run
completes the sweep with the rows an uninterrupted one gives."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from deform_env.provenance import code_version, is_current, numerics, provenance
from deform_lab.evaluation import RowsFile, evaluate

ARGS = ["--policy", "path-follower", "--scenario", "corridor", "--episodes", "8", "--max-cycles", "120", "--workers", "1"]
TIMING = ("policy_ms_mean", "policy_ms_p95")


def _eval(out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "deform_lab.cli", "eval", *ARGS, "--out", str(out), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _rows(path: Path) -> list[dict]:
    return RowsFile(path).read()[1]


def _strip(rows: list[dict]) -> list[dict]:
    return sorted(({k: v for k, v in r.items() if k not in TIMING} for r in rows), key=lambda r: r["seed"])


@pytest.mark.slow
def test_a_killed_sweep_keeps_its_rows_and_resumes_to_the_same_result(tmp_path):
    full = tmp_path / "full"
    assert _eval(full).wait(timeout=300) == 0
    cut = tmp_path / "cut"
    proc = _eval(cut)
    deadline = time.time() + 240
    while time.time() < deadline and len(_rows(cut / "rows.jsonl")) < 3:
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)  # a time limit: no chance to clean up
    proc.wait(timeout=30)
    kept = _rows(cut / "rows.jsonl")
    assert 3 <= len(kept) < 8, f"{len(kept)} rows on disk"
    prov = RowsFile(cut / "rows.jsonl").read()[0]
    assert prov["code_version"] == code_version() and prov["versions"]["numpy"]
    assert prov["openblas"] and all(core.isidentifier() for core in prov["openblas"].values()), prov["openblas"]  # the kernel that ran
    assert prov["numerics"] == numerics() and prov["numerics"].split("/")[1] in ("AVX-512", "AVX2", "baseline")
    refused = _eval(cut)
    assert refused.wait(timeout=120) == 2 and "--resume" in refused.stderr.read()
    assert _eval(cut, "--resume").wait(timeout=300) == 0
    resumed = json.loads((cut / "rows.json").read_text())
    assert len(resumed) == 8 and len(_rows(cut / "rows.jsonl")) == 8
    assert _strip(resumed) == _strip(json.loads((full / "rows.json").read_text()))


@pytest.mark.slow
@pytest.mark.parametrize("workers", [1, 2])
def test_ctrl_c_stops_the_sweep_and_writes_the_table_of_what_is_done(tmp_path, workers):
    out = tmp_path / "int"
    proc = subprocess.Popen([sys.executable, "-m", "deform_lab.cli", "eval", "--policy", "path-follower", "--scenario", "corridor", "--episodes", "40",
                             "--max-cycles", "200", "--workers", str(workers), "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.time() + 240
    while time.time() < deadline and len(_rows(out / "rows.jsonl")) < 2:
        time.sleep(0.1)
    t0 = time.time()
    os.killpg(proc.pid, signal.SIGINT)
    assert proc.wait(timeout=30) == 130, proc.stderr.read()[-2000:]
    assert time.time() - t0 < 10
    assert len(_rows(out / "rows.jsonl")) < 40
    assert (out / "table.md").exists() and "path-follower" in (out / "table.md").read_text()


def test_rows_of_other_code_are_not_reused_unless_allowed(tmp_path):
    path = tmp_path / "rows.jsonl"
    store = RowsFile(path)
    store.start(provenance(1))
    old = evaluate(["random"], ["open"], [0], max_cycles=5, workers=1, progress=False)[0]
    store.append({**old, "code_version": "0.0.1+gdeadbeef"})
    rows = evaluate(["random"], ["open"], [0], max_cycles=5, workers=1, progress=False, rows_file=path, resume=True)
    assert rows[0]["code_version"] == code_version() and not rows[0].get("stale")
    path.unlink()
    store.start(provenance(1))
    store.append({**old, "code_version": "0.0.1+gdeadbeef"})
    rows = evaluate(["random"], ["open"], [0], max_cycles=5, workers=1, progress=False, rows_file=path, resume=True, allow_stale=True)
    assert rows[0]["stale"] and rows[0]["code_version"] == "0.0.1+gdeadbeef"
    with pytest.raises(ValueError, match="already holds 1 rows"):
        evaluate(["random"], ["open"], [0], max_cycles=5, workers=1, progress=False, rows_file=path)


def test_rows_of_other_numerics_are_not_reused(tmp_path):
    """A row is reproduced bit for bit only with the numerics (OpenBLAS kernel, NumPy SIMD) that
    made it: a resumed sweep runs the episode again when they differ, even at the same code version."""
    path = tmp_path / "rows.jsonl"
    store = RowsFile(path)
    store.start(provenance(1))
    old = evaluate(["random"], ["open"], [0], max_cycles=5, workers=1, progress=False)[0]
    assert old["numerics"] == numerics() and not old["numerics"].startswith("unknown") and is_current(old)
    store.append({**old, "numerics": "Prescott/SSE", "time": -1.0})
    assert not is_current({**old, "numerics": "Prescott/SSE"})
    rows = evaluate(["random"], ["open"], [0], max_cycles=5, workers=1, progress=False, rows_file=path, resume=True)
    assert rows[0]["numerics"] == numerics() and rows[0]["time"] == old["time"]


def _swallowed_interrupt(job):
    """Ctrl-C landing where Python drops it (a finaliser, e.g. pymunk's space free)."""
    try:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    return job


def test_a_swallowed_ctrl_c_still_stops_the_sweep_at_the_next_job():
    from deform_env.parallel import interruptible, iter_parallel

    # the handler the process started with: Python's default, or SIG_IGN where the suite was
    # started in the background by a shell without job control (which ignores SIGINT there)
    before = signal.getsignal(signal.SIGINT)
    done = []
    with pytest.raises(KeyboardInterrupt), interruptible():
        for job, _ in iter_parallel(_swallowed_interrupt, range(5), workers=1):
            done.append(job)
    assert done == []
    assert signal.getsignal(signal.SIGINT) is before
