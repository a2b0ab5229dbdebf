"""The evaluation harness and `deform eval`."""

import csv
import json

import numpy as np
import pytest

import deform_env
from deform_env.geometry import rotate
from deform_env.metrics import (
    formation_distance_error,
    procrustes_se2_error,
    procrustes_sim_error,
    similarity_error,
    time_average,
    translation_rms_error,
)
from deform_lab.cli import main
from deform_lab.evaluation import aggregate, evaluate, format_table

TIMING = ("policy_ms_mean", "policy_ms_p95")


def _strip(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


@pytest.mark.slow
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
    """Rows carry the errors against the policy's own target, the nominal start formation and the
    oracle, with the values the metric functions give.  Known cases (tests/still_team.py): a team
    that stands still and reports its own positions translated scores 0 on every error; turned
    40 degrees, 0 on the shape errors and the E_dist of the turn; with one robot 0.3 m off, E_dist
    0.6 m (one robot off by d gives 2 d) and a clearly positive E_sim."""
    rows = evaluate(["deform", "still_team:shifted", "still_team:rotated", "still_team:distorted"], ["open"], [0], workers=1,
                    max_cycles=40, progress=False)
    by = {r["policy"]: r for r in rows}
    assert all(r["ok"] for r in rows), [r["error"] for r in rows]
    expert = by["deform"]
    assert expert["formations"].startswith("line") and 0.0 < expert["e_dist_own"] < 2.0
    env = deform_env.parallel_env(scenario="open")
    env.reset(seed=0)  # the start the rows' episodes had: the still teams keep it
    p = env.world.positions
    h = env.world.headings
    nominal = rotate(env.library[env.start_formation].slots, float(np.arctan2(np.sin(h).mean(), np.cos(h).mean())))
    fns = {"e_dist": formation_distance_error, "e_sim": similarity_error, "e_T": translation_rms_error,
           "e_SE2": procrustes_se2_error, "e_Sim": procrustes_sim_error}
    from still_team import SHIFT, push, turn

    for key, own in (("still_team:shifted", p + SHIFT), ("still_team:rotated", turn(p)), ("still_team:distorted", push(p))):
        r = by[key]
        for name, fn in fns.items():
            assert r[f"{name}_own"] == pytest.approx(fn(p, own), abs=1e-5), (key, name)
            assert r[f"{name}_nominal"] == pytest.approx(fn(p, nominal), abs=1e-5), (key, name)
    shifted, rotated, distorted = by["still_team:shifted"], by["still_team:rotated"], by["still_team:distorted"]
    assert all(abs(shifted[f"{m}_own"]) < 1e-5 for m in fns)
    assert all(abs(rotated[f"{m}_own"]) < 1e-5 for m in ("e_sim", "e_SE2", "e_Sim")) and rotated["e_dist_own"] > 1.0
    assert distorted["e_dist_own"] == pytest.approx(0.6, abs=1e-5) and distorted["e_sim_own"] > 0.02
    assert shifted["e_dist_nominal"] > 0.05  # the perturbed start is off the nominal line, by a known amount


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


@pytest.mark.slow
def test_episode_metrics_from_the_env_include_every_target_and_effort():
    """The episode's own and nominal errors and its effort equal what the metric functions give on
    the recorded episode: samples every 0.5 s (steps 1, 6, 11, ...), time-averaged."""
    from deform_env.actions import action_to_command
    from deform_env.formations import mean_heading
    from deform_policies import make_policy

    env = deform_env.parallel_env(scenario="corridor", max_cycles=200)
    seen = []

    class Record:
        def on_step(self, env, step):
            acts = np.array([step.actions[a] for a in env.possible_agents], float)
            seen.append((env.world.positions.copy(), env.world.headings.copy(), np.asarray(step.target["positions"], float), acts))

    ep = deform_env.rollout(env, make_policy("deform"), seed=0, hooks=[Record()]).metrics
    for k in ("e_dist_own", "e_sim_own", "e_dist_nominal", "e_dist_oracle", "control_effort", "rms_dw", "path_length_ratio"):
        assert k in ep and np.isfinite(ep[k]), k
    assert len(seen) == 200
    slots = env.library[env.start_formation].slots
    samples = seen[::5]  # t = 0.1, 0.6, 1.1, ... s
    for name, fn in (("e_dist", formation_distance_error), ("e_sim", similarity_error), ("e_SE2", procrustes_se2_error)):
        own = time_average([fn(p, t) for p, _, t, _ in samples])
        nominal = time_average([fn(p, rotate(slots, float(mean_heading(h)))) for p, h, _, _ in samples])
        assert ep[f"{name}_own"] == pytest.approx(own, rel=1e-9, abs=1e-12), name
        assert ep[f"{name}_nominal"] == pytest.approx(nominal, rel=1e-9, abs=1e-12), name
    assert ep["e_dist_own"] > 0.05 and ep["e_dist_oracle"] > 0  # a real team in a funnel is never exact
    v, w = action_to_command(np.array([a for *_, a in seen]), env.robot.v_max, env.robot.w_max)
    assert ep["control_effort"] == pytest.approx(float((v**2 + w**2).mean(axis=1).sum() * env.physics_config.dt), rel=1e-9)
    dw = np.diff(w, axis=0) / env.physics_config.dt
    assert ep["rms_dw"] == pytest.approx(float(np.sqrt((dw**2).mean(axis=1).sum() / 199)), rel=1e-9)
    assert ep["oracle_formations"][0] == "line"  # 3.47 m at the mouth: the line fits
    assert 0.2 < ep["path_length_ratio"] < 0.6  # truncated after 20 s, about a third of the way


def test_the_safe_learning_rates_are_counted_apart():
    """Safety (no contact), goal reaching (contacts or not) and success (both) from known rows."""
    rows = [
        {"policy": "p", "scenario": "s", "seed": 0, "success": True, "reached_goal": True, "collisions": 0, "robot_robot_collisions": 0, "robot_obstacle_collisions": 0},
        {"policy": "p", "scenario": "s", "seed": 1, "success": False, "reached_goal": True, "collisions": 3, "robot_robot_collisions": 1, "robot_obstacle_collisions": 2},
        {"policy": "p", "scenario": "s", "seed": 2, "success": False, "reached_goal": False, "collisions": 0, "robot_robot_collisions": 0, "robot_obstacle_collisions": 0},
        {"policy": "p", "scenario": "s", "seed": 3, "success": False, "reached_goal": False, "collisions": 1, "robot_robot_collisions": 0, "robot_obstacle_collisions": 1},
    ]
    (a,) = aggregate(rows)
    assert (a["success_rate"], a["safety_rate"], a["goal_rate"]) == (0.25, 0.5, 0.5)
    assert (a["robot_robot_mean"], a["robot_obstacle_mean"]) == (0.25, 0.75)
    assert "| p | s | 4 | 25 [" in format_table([a]) and "0.25 / 0.75" in format_table([a])


def test_each_session_that_adds_rows_records_its_provenance(tmp_path):
    import json

    rows = tmp_path / "rows.jsonl"

    def provenance_lines() -> list[dict]:
        recs = [json.loads(line) for line in rows.read_text().splitlines()]
        return [r["provenance"] for r in recs if "provenance" in r and len(r) == 1]

    evaluate(["random"], ["open"], [0], max_cycles=5, workers=1, progress=False, rows_file=rows, resume=True)
    evaluate(["random"], ["open"], [0, 1], max_cycles=5, workers=1, progress=False, rows_file=rows, resume=True)
    evaluate(["random"], ["open"], [0, 1], max_cycles=5, workers=1, progress=False, rows_file=rows, resume=True)  # nothing to add
    provs = provenance_lines()
    assert len(provs) == 2 and all({"cpu", "workers", "date", "code_version"} <= set(p) for p in provs)


def test_a_misspelt_policy_or_scenario_stops_the_sweep_before_any_episode(tmp_path, capsys):
    """``deform eval`` names the bad name and exits 2, with no rows written: before, every
    episode failed one by one into a table of 0 % successes, and the command exited 0."""
    from deform_lab.cli import main

    for args, match in ((["--policy", "defrom", "--scenario", "corridor"], "unknown policy 'defrom'"),
                        (["--policy", "random", "--scenario", "coridor"], "unknown scenario 'coridor'")):
        out = tmp_path / args[1]
        assert main(["eval", *args, "--episodes", "2", "--workers", "1", "--out", str(out)]) == 2
        assert match in capsys.readouterr().err
        assert not (out / "rows.jsonl").exists()
    with pytest.raises(ValueError, match="unknown policy"):
        evaluate(["nope"], ["open"], [0], workers=1, progress=False)
