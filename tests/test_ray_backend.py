"""The evaluation harness on Ray (``evaluate(..., backend="ray")``): the rows of the local pool,
and a lost worker's episode reported, never dropped."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from deform_lab.evaluation import evaluate  # noqa: E402

#: measured, not computed: they differ from run to run on any backend
TIMING = ("policy_ms_mean", "policy_ms_p95")


@pytest.fixture(scope="module")
def local_ray():
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(Path(__file__).parent), old) if p)  # the tests' policy modules
    from deform_lab.ray_backend import init

    init(num_cpus=2)
    yield
    ray.shutdown()
    if old is None:
        os.environ.pop("PYTHONPATH", None)
    else:
        os.environ["PYTHONPATH"] = old


def _strip(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


@pytest.mark.slow
def test_ray_rows_are_the_local_rows(local_ray, tmp_path):
    args = (["deform", "random"], ["open"], [0, 1])
    local = evaluate(*args, workers=1, max_cycles=40, progress=False)  # in this process (1 and 2 workers agree: test_evaluation.py)
    on_ray = evaluate(*args, workers=2, max_cycles=40, progress=False, backend="ray", rows_file=tmp_path / "rows.jsonl")
    assert len(on_ray) == 4 and all(r["ok"] for r in on_ray)
    assert _strip(on_ray) == _strip(local)
    assert '"backend": "ray"' in (tmp_path / "rows.jsonl").read_text().splitlines()[0]


@pytest.mark.slow
def test_a_dead_worker_is_a_failed_row_and_the_others_finish(local_ray, tmp_path):
    rows = evaluate(["dying_policy:DyingPolicy", "random"], ["open"], [0], max_cycles=20, progress=False, backend="ray", rows_file=tmp_path / "rows.jsonl")
    by = {r["policy"]: r for r in rows}
    assert by["random"]["ok"] and not by["dying_policy:DyingPolicy"]["ok"]
    assert by["dying_policy:DyingPolicy"]["error"].startswith("WorkerLost: ray worker lost after 2 retries")
    # the failed row is on disk, and --resume runs that episode again
    assert sum('"WorkerLost' in line for line in (tmp_path / "rows.jsonl").read_text().splitlines()) == 1


def test_an_unknown_backend_is_refused():
    with pytest.raises(ValueError, match="backend must be 'local' or 'ray'"):
        evaluate(["random"], ["open"], [0], backend="dask")


@pytest.mark.slow
def test_expert_demonstrations_as_ray_tasks_are_the_local_ones(local_ray):
    from deform_lab.ray_backend import ray_map
    from deform_train.imitation import collect_demonstrations

    local = collect_demonstrations(["corridor"], [0, 1], workers=1, max_cycles=15)
    on_ray = collect_demonstrations(["corridor"], [0, 1], workers=2, max_cycles=15, mapper=ray_map)
    assert on_ray.samples == local.samples == 2 * 15 * 4
    for k in ("features", "actions", "episode"):
        assert on_ray[k].tobytes() == local[k].tobytes()


@pytest.mark.slow
def test_table2_runs_as_ray_tasks_give_the_local_rows(local_ray, tmp_path):
    import json

    from deform_lab.paper_tables import table2

    kw = {"policies": ["deform"], "repeats": 1, "transitions": [("P1", "P2"), ("P3", "P4")]}
    table2(out=str(tmp_path / "local"), workers=1, **kw)  # in this process
    table2(out=str(tmp_path / "ray"), backend="ray", workers=2, **kw)

    def rows(d):
        return sorted(({k: v for k, v in r.items() if k != "wall_s"} for r in json.loads((tmp_path / d / "table2_rows.json").read_text())), key=str)

    assert rows("ray") == rows("local") and len(rows("ray")) == 2


@pytest.mark.slow
def test_the_ray_overhead_benchmark_runs_at_a_tiny_size(local_ray, monkeypatch, capsys):
    """``benchmarks/ray_overhead.py --json`` at a tiny size, in this process and on the module's
    Ray (its ``init`` joins the running one), so the suite starts one Ray, not two."""
    import importlib.util
    import json
    import sys

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "ray_overhead.py"
    spec = importlib.util.spec_from_file_location("ray_overhead", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    monkeypatch.setattr(sys, "argv", [str(path), "--episodes", "2", "--rounds", "1", "--max-cycles", "5", "--policy", "random", "--json"])
    bench.main()
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["same_rows"] and set(res["per_episode_s"]) == {"local, 1 worker", "local, 2 workers", "ray, 2 CPUs"}
