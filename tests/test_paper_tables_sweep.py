"""Tables II and III as resumable sweeps of stamped rows, and the other resumable steps of
``make results`` (the figures, the learning benchmark's eval stage).

Tiny plans only: Table II with one cheap method (``orca``), two transitions and two seeds in
this process (4 runs); Table III with the path follower, one seed and 5 steps per episode; the
figures and the learning eval with their episodes replaced by stand-ins.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from deform_env.provenance import ROW_SCHEMA, code_version, numerics, row_stamp, stamp_label
from deform_lab import paper_figures, paper_tables
from deform_lab.cli import main
from deform_lab.evaluation import RowsFile

PLAN = {"policies": ["orca"], "repeats": 2, "workers": 1, "transitions": [("P1", "P2"), ("P2", "P3")]}
RUNS = 4
OTHER = "0.0.1+gdeadbeef"  # a code version that is not the running one


def _json_rows(out: Path, which: str = "table2") -> list[dict]:
    return json.loads((out / f"{which}_rows.json").read_text())


def _file(out: Path, which: str = "table2") -> tuple[list[dict], list[dict]]:
    """(rows, provenance records) of OUT/WHICH_rows.jsonl, in file order."""
    path = out / f"{which}_rows.jsonl"
    recs = [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []
    return [r for r in recs if "provenance" not in r], [r["provenance"] for r in recs if "provenance" in r]


def _no_wall(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def _no_timing(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in ("wall_s", "policy_ms_mean", "policy_ms_p95")} for r in rows]


@pytest.fixture()
def counted(monkeypatch):
    """Count the runs :func:`paper_tables.table2` makes (``workers=1``: in this process)."""
    real, calls = paper_tables.run_transition, []

    def run(*args, **kw):
        calls.append(args)
        return real(*args, **kw)

    monkeypatch.setattr(paper_tables, "run_transition", run)
    return calls


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> list[dict]:
    """The rows of an uninterrupted sweep of PLAN."""
    out = tmp_path_factory.mktemp("uninterrupted")
    paper_tables.table2(**PLAN, out=str(out))
    rows = _json_rows(out)
    assert len(rows) == RUNS and len(_file(out)[0]) == RUNS
    return rows


def test_table2_rows_are_stamped_with_the_code_version(reference):
    assert all(r["code_version"] == code_version() and r["row_schema"] == ROW_SCHEMA for r in reference)
    assert "stale" not in json.dumps(reference)


def test_an_interrupted_table2_sweep_resumes_to_the_rows_of_an_uninterrupted_one(tmp_path, monkeypatch, reference):
    real, done = paper_tables.run_transition, []

    def ctrl_c_after_two(*args, **kw):
        if len(done) == 2:
            raise KeyboardInterrupt
        done.append(real(*args, **kw))
        return done[-1]

    monkeypatch.setattr(paper_tables, "run_transition", ctrl_c_after_two)
    with pytest.raises(KeyboardInterrupt):
        paper_tables.table2(**PLAN, out=str(tmp_path))
    rows, sessions = _file(tmp_path)
    assert len(rows) == 2 and len(sessions) == 1  # the finished runs are on disk, after a provenance line
    assert sessions[0]["code_version"] == code_version()
    assert not (tmp_path / "table2_rows.json").exists()  # no table of a partial sweep

    with pytest.raises(ValueError, match="--resume"):  # a file with rows is completed, never mixed into
        paper_tables.table2(**PLAN, out=str(tmp_path))

    ran = []
    monkeypatch.setattr(paper_tables, "run_transition", lambda *a, **kw: ran.append(a) or real(*a, **kw))
    text = paper_tables.table2(**PLAN, out=str(tmp_path), resume=True)
    assert len(ran) == RUNS - 2  # only the missing runs
    rows, sessions = _file(tmp_path)
    assert len(rows) == RUNS and len(sessions) == 2
    assert _no_wall(_json_rows(tmp_path)) == _no_wall(reference)
    assert "2 runs now" in text and f"2 runs from {tmp_path / 'table2_rows.jsonl'} (--resume)" in text

    ran.clear()
    paper_tables.table2(**PLAN, out=str(tmp_path), resume=True)  # complete: runs nothing, adds no session
    assert ran == [] and len(_file(tmp_path)[1]) == 2
    assert _no_wall(_json_rows(tmp_path)) == _no_wall(reference)


def _file_with_one_stale_row(out: Path, reference: list[dict]) -> dict:
    """OUT/table2_rows.jsonl holding the reference rows, the first made by another code version
    (and with a convergence time no run gives)."""
    store = RowsFile(out / "table2_rows.jsonl")
    store.start({"code_version": OTHER})
    fake = {**reference[0], "code_version": OTHER, "t_conv_dist": 99.0}
    for r in [fake, *reference[1:]]:
        store.append(r)
    return fake


def test_rows_of_another_code_version_run_again_without_allow_stale(tmp_path, counted, reference):
    _file_with_one_stale_row(tmp_path, reference)
    text = paper_tables.table2(**PLAN, out=str(tmp_path), resume=True)
    assert counted == [("orca", reference[0]["start"], reference[0]["target"], reference[0]["seed"])]
    assert _no_wall(_json_rows(tmp_path)) == _no_wall(reference)
    assert "1 runs whose rows there were made by other code versions ran again" in text
    assert "other code versions (reused" not in text

    # the file now holds both rows of that run: --allow-stale takes the one of this version
    counted.clear()
    text = paper_tables.table2(**PLAN, out=str(tmp_path), resume=True, allow_stale=True)
    assert counted == [] and _no_wall(_json_rows(tmp_path)) == _no_wall(reference)
    assert "other code versions (reused" not in text


def test_rows_of_another_code_version_are_reused_and_marked_with_allow_stale(tmp_path, counted, reference):
    fake = _file_with_one_stale_row(tmp_path, reference)
    text = paper_tables.table2(**PLAN, out=str(tmp_path), resume=True, allow_stale=True)
    assert counted == []
    rows = _json_rows(tmp_path)
    assert rows[0] == {**fake, "stale": True}
    assert _no_wall(rows[1:]) == _no_wall(reference[1:]) and not any(r.get("stale") for r in rows[1:])
    note = f"1 of {RUNS} rows from other code versions (reused with --allow-stale): {stamp_label(fake)}: 1."
    assert note in text
    assert paper_tables.render_table2(rows).endswith(note)  # the documents' tables say so too
    assert not paper_tables.render_table2(reference).endswith(note)


def test_reuse_of_a_json_without_code_versions_is_refused_unless_allow_stale(tmp_path, counted, capsys, reference):
    unversioned = tmp_path / "old_rows.json"
    unversioned.write_text(json.dumps([{k: v for k, v in r.items() if k not in ("code_version", "row_schema", "numerics")} for r in reference]))
    with pytest.raises(ValueError, match="no code version: 4.*--allow-stale"):
        paper_tables.table2(**PLAN, reuse=str(unversioned))
    assert counted == []

    cli = tmp_path / "cli"
    assert main(["bench", "table2", "--policy", "orca", "--reuse", str(unversioned), "--out", str(cli)]) == 2
    err = capsys.readouterr().err
    assert "deprecated" in err and "were made by other code" in err and "--allow-stale" in err
    assert counted == [] and not cli.exists()

    out = tmp_path / "allowed"
    text = paper_tables.table2(**PLAN, reuse=str(unversioned), allow_stale=True, out=str(out))
    assert counted == []
    rows = _json_rows(out)
    assert all(r["stale"] for r in rows) and len(rows) == RUNS
    assert f"{RUNS} of {RUNS} rows from other code versions (reused with --allow-stale): no code version: {RUNS}." in text

    versioned = tmp_path / "rows.json"  # rows of the running version are reused as before
    versioned.write_text(json.dumps(reference))
    text = paper_tables.table2(**PLAN, reuse=str(versioned))
    assert counted == [] and f"{RUNS} runs reused from {versioned}" in text and "other code versions" not in text


def test_table3_resumes_through_evaluate_and_reruns_rows_of_another_version(tmp_path):
    plan = {"policies": ["path-follower"], "episodes": 1, "workers": 1, "max_cycles": 5}
    paper_tables.table3(**plan, out=str(tmp_path))
    rows, sessions = _file(tmp_path, "table3")
    assert len(rows) == 2 and len(sessions) == 1 and all(r["code_version"] == code_version() for r in rows)
    first = _json_rows(tmp_path, "table3")
    assert [(r["scenario"], r["seed"]) for r in first] == [("corridor", 0), ("obstacle_rich", 0)]

    paper_tables.table3(**plan, out=str(tmp_path), resume=True)
    assert len(_file(tmp_path, "table3")[0]) == 2 and len(_file(tmp_path, "table3")[1]) == 1  # nothing ran

    RowsFile(tmp_path / "table3_rows.jsonl").append({**first[0], "code_version": OTHER, "time": 999.0})  # now the corridor run's last row
    text = paper_tables.table3(**plan, out=str(tmp_path), resume=True, allow_stale=True)
    assert len(_file(tmp_path, "table3")[0]) == 3  # nothing ran: the row of this version counts
    assert _json_rows(tmp_path, "table3") == first and "other code versions" not in text

    paper_tables.table3(**plan, out=str(tmp_path), resume=True)  # a row of this version exists: nothing runs
    assert len(_file(tmp_path, "table3")[0]) == 3

    stale_only = tmp_path / "stale"
    store = RowsFile(stale_only / "table3_rows.jsonl")
    store.start({"code_version": OTHER})
    store.append({**first[0], "code_version": OTHER, "time": 999.0})
    store.append(first[1])
    text = paper_tables.table3(**plan, out=str(stale_only), resume=True, allow_stale=True)
    assert len(_file(stale_only, "table3")[0]) == 2
    assert _json_rows(stale_only, "table3")[0]["stale"] is True and "1 of 2 rows from other code versions" in text
    paper_tables.table3(**plan, out=str(stale_only), resume=True)
    rows, sessions = _file(stale_only, "table3")
    assert len(rows) == 3 and len(sessions) == 2  # the stale episode ran again, in a session of its own
    assert _no_timing(_json_rows(stale_only, "table3")) == _no_timing(first)


class _Env:
    steps = 10

    class physics_config:  # noqa: N801  (the env's PhysicsConfig, as far as the figures read it)
        dt = 0.1


def test_figures_resume_makes_only_what_this_code_version_has_not(tmp_path, monkeypatch):
    import deform_env.rendering

    made = []
    monkeypatch.setattr(paper_figures, "_record", lambda *a, **kw: (_Env(), {"t": [0.0, 0.5], "e_sim": [0.1, 0.0], "e_dist": [1.0, 0.2], "formation": ["line", "line"]}))

    def plot(env, path, title=""):
        made.append(Path(path).name)
        Path(path).write_bytes(b"png")
        return Path(path)

    monkeypatch.setattr(deform_env.rendering, "plot_episode", plot)
    first = paper_figures.figures(str(tmp_path), resume=True)
    assert len(first) == 3 + len(paper_figures.BASELINE_FIGURE_POLICIES) and all(p.exists() for p in first)
    versions = json.loads((tmp_path / paper_figures.FIGURE_VERSIONS).read_text())
    assert set(versions.values()) == {stamp_label(row_stamp())} and "baselines/corridor_park.png" in versions
    assert paper_figures.figures(str(tmp_path), resume=True) == []
    versions["fig8_obstacle_rich.png"] = OTHER
    (tmp_path / paper_figures.FIGURE_VERSIONS).write_text(json.dumps(versions))
    (tmp_path / "baselines" / "corridor_orca.png").unlink()
    again = paper_figures.figures(str(tmp_path), resume=True)
    assert sorted(p.name for p in again) == ["corridor_orca.png", "fig8_obstacle_rich.png"]
    assert len(paper_figures.figures(str(tmp_path))) == len(first)  # without resume: every figure


def _learning():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "learning.py"
    spec = importlib.util.spec_from_file_location("learning_benchmark", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_learning_eval_runs_its_plan_on_the_evaluation_seeds_and_resumes(tmp_path, monkeypatch):
    """benchmarks/learning.py evaluates every (policy, scenario) of its plan on seeds 900 up,
    into one rows file with resume on (so a rerun runs only what this code version lacks), and
    the expert on the first corridor seeds for the compute per step."""
    import deform_lab.evaluation

    learning = _learning()
    calls = []

    def fake_evaluate(policies, scenarios, seeds, workers=None, rows_file=None, resume=False, progress=True):
        calls.append((tuple(policies), tuple(scenarios), tuple(seeds), rows_file, resume))
        return []

    monkeypatch.setattr(deform_lab.evaluation, "evaluate", fake_evaluate)
    rows = tmp_path / "rows.jsonl"
    learning.evaluate_plan(rows, 3, 1)
    want = [((p,), sc, (900, 901, 902), rows, True) for p, sc in learning.PLAN]
    want.append((("deform",), ("corridor",), tuple(range(900, 900 + learning.SPEED_EPISODES)), rows, True))
    assert calls == want
    assert all(k in range(900, 1000) for c in calls for k in c[2])


def test_evaluate_resume_takes_one_row_per_episode_the_last_of_this_version(tmp_path):
    from deform_lab.evaluation import evaluate

    key = {"policy": "path-follower", "scenario": "corridor", "seed": 0, "num_robots": 4, "max_cycles": 5, "ok": True}
    store = RowsFile(tmp_path / "rows.jsonl")
    store.start({"code_version": OTHER})
    store.append({**key, **row_stamp(), "time": 1.0})
    store.append({**key, "code_version": OTHER, "row_schema": ROW_SCHEMA, "numerics": numerics(), "time": 2.0})
    store.append({**key, "seed": 1, "code_version": OTHER, "row_schema": ROW_SCHEMA, "numerics": numerics(), "time": 3.0})
    store.append({**key, "seed": 1, "code_version": OTHER, "row_schema": ROW_SCHEMA, "numerics": numerics(), "time": 4.0})
    rows = evaluate(["path-follower"], ["corridor"], [0, 1], workers=1, max_cycles=5, progress=False, rows_file=store.path, resume=True, allow_stale=True)
    assert [(r["seed"], r["time"], bool(r.get("stale"))) for r in rows] == [(0, 1.0, False), (1, 4.0, True)]  # nothing ran
