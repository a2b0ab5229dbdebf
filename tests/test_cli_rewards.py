"""The `deform` command and the reward terms."""

import json
import subprocess
import sys

import numpy as np
import pytest

import deform_env
from deform_lab.cli import main


def test_deform_run_json(capsys, tmp_path):
    assert main(["run", "--scenario", "open", "--policy", "path-follower", "--seed", "0", "--max-cycles", "60", "--json", "--out", str(tmp_path)]) == 0
    m = json.loads(capsys.readouterr().out)
    for k in ("success", "collisions", "time", "formations"):
        assert k in m
    assert m["time"] == 6.0 and m["formations"][0] == "line"
    assert (tmp_path / "open.png").stat().st_size > 1000


def test_deform_run_bad_input(capsys):
    assert main(["run", "--scenario", "nowhere", "--policy", "path-follower"]) == 2
    assert "unknown scenario" in capsys.readouterr().err
    assert main(["run", "--scenario", "open", "--policy", "nobody"]) == 2


def test_deform_scenarios_console_script():
    out = subprocess.run([sys.executable, "-m", "deform_lab.cli", "scenarios"], capture_output=True, text=True, check=True).stdout
    for name in deform_env.SCENARIO_NAMES:
        assert name in out


def test_reward_terms_add_up_and_goal_bonus_once():
    env = deform_env.parallel_env(scenario="open", goal_radius=100.0)
    env.reset(seed=0)
    _, rew, term, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    assert all(term.values())  # everybody already within the (huge) goal radius
    t = infos["robot_0"]["reward_terms"]
    assert rew["robot_0"] == sum(t.values())
    assert t["goal"] == env.reward_config.w_goal and t["time"] == -env.reward_config.w_time


def test_progress_reward_is_positive_when_moving_along_the_path():
    env = deform_env.parallel_env(scenario="open")
    env.reset(seed=0)
    total = 0.0
    for _ in range(20):
        _, _, _, _, infos = env.step({a: np.array([1.0, 0.0]) for a in env.agents})
        total += infos["robot_0"]["reward_terms"]["progress"]
    assert 20 * 0.1 * 0.22 * 0.8 < total < 20 * 0.1 * 0.22 * 1.01


def test_per_robot_rewards():
    from deform_env.rewards import RewardConfig, compute_rewards

    r, terms = compute_rewards(RewardConfig(per_robot=True), np.array([0.1, 0.0]), 0.0, np.array([0, 2]), False)
    assert terms["progress"][0] > terms["progress"][1] and terms["collision"][1] == -2.0


@pytest.mark.slow
def test_the_throughput_benchmark_runs_against_the_installed_mpe2():
    """``make bench`` must survive MPE2 renaming its env (v3 -> v4 in 1.2); the other sections
    (VMAS, PPO) run at their tiny size when their peers are installed."""
    import importlib.util
    import json
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "env_throughput.py"
    sections = "single,vector,ppo" if importlib.util.find_spec("vmas") is not None else "single,ppo"
    rows = Path(tempfile.mkdtemp()) / "throughput.json"
    cmd = [sys.executable, str(script), "--steps", "60", "--rounds", "1", "--tiny", "--sections", sections, "--single-profile", "--json", "--out", str(rows)]
    res = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1])
    doc = json.loads(rows.read_text())  # --out: the same figures, stamped
    assert doc["provenance"]["code_version"] and doc["single"] == res["single"] and doc["argv"][-2:] == ["--out", str(rows)]
    assert res["peer"].startswith("mpe2_simple_spread_v") and res["ratio_N4_vs_mpe2"] > 0
    assert res["ppo"]["rollout_ratio"] > 0 and set(res["ppo"]["settings"]) == {"n_steps", "batch_size", "n_epochs", "net_arch"}
    assert res["ppo"]["torch_threads"] == 1  # --ppo-torch-threads' default
    prof = res["single"]["profile"]  # --single-profile: the largest N's steps under cProfile (N = 4 when tiny)
    assert prof["env"] == "deform_corridor_N4" and prof["profiled_us_per_step"] > 0
    assert any(r["function"].endswith("(sense)") and r["us_per_step"] > 0 for r in prof["top_tottime"])
    bad = subprocess.run([sys.executable, str(script), "--sections", "ppo", "--single-profile"], capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and "--single-profile needs the single section" in bad.stderr
    bad = subprocess.run([sys.executable, str(script), "--sections", "ppo", "--ppo-torch-threads", "-1"], capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and "--ppo-torch-threads must be 0" in bad.stderr
    if "vector" in res:
        assert res["vector"]["results"]["B8"]["torch1"]["ratio_vs_vmas_torch1"] > 0


@pytest.mark.slow
def test_the_expert_step_benchmark_runs_at_a_tiny_size(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "expert_step.py"
    rows = tmp_path / "step.json"
    # one team size (each costs two episodes and two MPC worker processes, with the busy process running beside them)
    out = subprocess.run([sys.executable, str(script), "--steps", "3", "--robots", "4", "--json", "--load", "1", "--out", str(rows)], capture_output=True, text=True, check=True, timeout=600).stdout
    res = json.loads(out.strip().splitlines()[-1])
    assert [(t["num_robots"], t["workers"]) for t in res["team"]] == [(4, 1), (4, 2)] and res["mpc"]["ipopt"]["solves"] == 3
    doc = json.loads(rows.read_text())  # --out: the same figures, stamped
    assert doc["load"] == 1 and doc["steps"] == 3 and doc["team"] == res["team"] and doc["provenance"]["code_version"]
    bad = subprocess.run([sys.executable, str(script), "--load", "-1"], capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and "--load" in bad.stderr
    bad = subprocess.run([sys.executable, str(script), "--robots", "4,x"], capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and "--robots must be team sizes" in bad.stderr
    # several sizes (one is run above): the parse the loop over them reads
    import importlib.util

    spec = importlib.util.spec_from_file_location("expert_step", script)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.team_sizes("4,12,15") == [4, 12, 15] and bench.team_sizes("4,x") == [] and bench.team_sizes("1") == []


def test_the_learning_benchmark_rebuilds_its_report_from_the_committed_rows(tmp_path):
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    from deform_lab.doc_blocks import read_block

    root = Path(__file__).resolve().parents[1]
    rows = tmp_path / "learning" / "rows.jsonl"
    rows.parent.mkdir()
    shutil.copy(root / "docs" / "results" / "learning" / "rows.jsonl", rows)
    shutil.copy(root / "docs" / "results" / "learning" / "speed.json", rows.with_name("speed.json"))
    doc = tmp_path / "learning.md"
    doc.write_text("# t\n\n<!-- learning-results:begin -->\nold\n<!-- learning-results:end -->\n\n"
                   "<!-- learning-acceptance:begin -->\n<!-- learning-acceptance:end -->\n\nkept\n")
    script = root / "benchmarks" / "learning.py"
    subprocess.run([sys.executable, str(script), "--stage", "report", "--rows", str(rows), "--doc", str(doc)], capture_output=True, text=True, check=True, timeout=600)
    block = read_block(doc, "learning-results")
    assert "old" not in block and doc.read_text().endswith("kept\n")
    committed = read_block(root / "docs" / "results" / "learning.md", "learning-results")
    assert block.replace("learning/rows.jsonl", "") == committed.replace("learning/rows.jsonl", ""), "learning.md is not what its rows give"
    for pol in ("`safe:pretrained:corridor`", "`pretrained:corridor`", "`safe:pretrained:general`"):
        assert pol in block
    accept = read_block(doc, "learning-acceptance")
    assert accept == read_block(root / "docs" / "results" / "learning.md", "learning-acceptance"), "learning.md's acceptance block is not what its rows give"
    assert accept.count("met") == 9 and ("**met**" in accept or "not met" in accept)
