"""The evaluation harness and `deform eval`."""

import csv
import json

from deform_lab.cli import main
from deform_lab.evaluation import aggregate, evaluate, format_table

TIMING = ("policy_ms_mean", "policy_ms_p95")


def _strip(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def test_two_workers_give_the_same_rows_as_one():
    args = (["path-follower"], ["corridor"], [0, 1])
    one = evaluate(*args, workers=1, max_cycles=60, progress=False)
    two = evaluate(*args, workers=2, max_cycles=60, progress=False)
    assert [r["seed"] for r in one] == [0, 1]
    assert _strip(one) == _strip(two)
    assert all(r["ok"] for r in one) and "e_dist_nominal" in one[0] and "e_sim_nominal" in one[0]


def test_a_policy_that_raises_gives_a_failed_row():
    rows = evaluate(["exploding_policy:ExplodingPolicy", "random"], ["open"], [0], workers=1, max_cycles=20, progress=False)
    bad = [r for r in rows if r["policy"].startswith("exploding")][0]
    assert not bad["ok"] and "boom" in bad["error"] and bad["success"] is False
    good = [r for r in rows if r["policy"] == "random"][0]
    assert good["ok"]
    table = aggregate(rows)
    assert table[0]["failed_runs"] == 1
    assert "exploding" in format_table(table)


def test_expert_rows_measure_against_its_own_target():
    rows = evaluate(["deform"], ["open"], [0], workers=1, max_cycles=40, progress=False)
    assert rows[0]["ok"] and rows[0]["e_dist_own"] >= 0 and rows[0]["formations"].startswith("line")


def test_cli_writes_csv_and_json(tmp_path, capsys):
    assert main(["eval", "--policy", "path-follower", "--scenario", "open", "--episodes", "2", "--max-cycles", "30", "--workers", "1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| path-follower | open | 2 |" in out
    rows = json.loads((tmp_path / "rows.json").read_text())
    assert len(rows) == 2 and {r["seed"] for r in rows} == {0, 1}
    with open(tmp_path / "rows.csv") as f:
        recs = list(csv.DictReader(f))
    assert len(recs) == 2 and recs[0]["policy"] == "path-follower"
    assert (tmp_path / "table.md").read_text().startswith("| policy")


def test_table2_transition_converges_and_reports_times():
    from deform_lab.paper_tables import run_transition

    r = run_transition("deform", "line", "triangle", seed=0, t_max=40.0)
    assert r["t_conv_dist"] is not None and 0.5 <= r["t_conv_dist"] < 40.0
    assert r["t_conv_sim"] is not None and r["collisions"] == 0


def test_episode_metrics_from_the_env_include_every_target_and_effort():
    import deform_env
    from deform_policies import make_policy

    ep = deform_env.rollout(deform_env.parallel_env(scenario="corridor", max_cycles=200), make_policy("deform"), seed=0).metrics
    for k in ("e_dist_own", "e_sim_own", "e_dist_nominal", "e_dist_oracle", "control_effort", "rms_dw", "path_length_ratio"):
        assert k in ep and ep[k] >= 0, k
    assert ep["oracle_formations"][0] == "line"  # 3.47 m at the mouth: the line fits
    assert 0.2 < ep["path_length_ratio"] < 0.6  # truncated after 20 s, about a third of the way
