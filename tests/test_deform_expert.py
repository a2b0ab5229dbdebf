"""The DEFORM expert end to end (4 robots, seeds 0-4), run in worker processes on all cores.

If a seed fails, the assertion message names the scenario and the seed and prints the episode's
metrics; seeds are never dropped.
"""

from __future__ import annotations

import os
from deform_lab.evaluation import process_pool

import numpy as np
import pytest

SEEDS = [0, 1, 2, 3, 4]
NAVIGATION = ["corridor", "obstacle_rich", "narrowing"]


def _navigate(args):
    scenario, seed, profile = args
    import deform_env
    from deform_policies.deform import DeformConfig, DeformPolicy

    env = deform_env.parallel_env(scenario=scenario, num_robots=4)
    pol = DeformPolicy(DeformConfig.released_code() if profile == "code" else None)
    obs, _ = env.reset(seed=seed)
    pol.reset(env.team_spec, seed=seed)
    while env.agents:
        obs, _, _, _, infos = env.step(pol.act(obs))
    ep = dict(infos["robot_0"]["episode"])
    ep["history"] = pol.formation_history()
    ep["diagnostics"] = dict(pol.diagnostics)
    return scenario, seed, profile, ep


def _converge(seed):
    import deform_env
    from deform_env.formations import label_free_error
    from deform_policies.deform import DeformPolicy

    env = deform_env.parallel_env(scenario="open", num_robots=4, max_cycles=600)
    pol = DeformPolicy(target_formation="triangle")
    obs, _ = env.reset(seed=seed)
    pol.reset(env.team_spec, seed=seed)
    errors = []
    while env.agents and env.steps < 600:
        obs, _, _, _, infos = env.step(pol.act(obs))
        errors.append(label_free_error(env.world.positions, env.library["triangle"], pol.heading))
        if len(errors) > 50 and max(errors[-50:]) < 0.1:
            break  # converged and held for 5 s
    return seed, errors, infos["robot_0"]["collision_count"]


@pytest.fixture(scope="module")
def episodes():
    jobs = [(s, seed, "paper") for s in NAVIGATION for seed in SEEDS]
    with process_pool(min(2, os.cpu_count() or 1)) as pool:
        nav = {(s, seed): ep for s, seed, _, ep in pool.map(_navigate, jobs)}
        conv = {seed: (err, coll) for seed, err, coll in pool.map(_converge, SEEDS)}
    return nav, conv


@pytest.mark.parametrize("seed", SEEDS)
def test_corridor_reaches_the_goal_without_collisions_using_two_formations(episodes, seed):
    ep = episodes[0][("corridor", seed)]
    assert ep["reached_goal"] and ep["collisions"] == 0, f"corridor seed {seed}: {ep}"
    assert len(set(ep["history"])) >= 2, f"corridor seed {seed} used only {ep['history']}"


@pytest.mark.parametrize("scenario", ["obstacle_rich", "narrowing"])
@pytest.mark.parametrize("seed", SEEDS)
def test_confined_scenarios_reach_the_goal_without_collisions(episodes, scenario, seed):
    ep = episodes[0][(scenario, seed)]
    assert ep["reached_goal"] and ep["collisions"] == 0, f"{scenario} seed {seed}: {ep}"


@pytest.mark.parametrize("seed", SEEDS)
def test_open_space_converges_from_line_to_triangle(episodes, seed):
    errors, collisions = episodes[1][seed]
    assert errors[0] > 0.3  # it starts far from the triangle
    assert max(errors[-50:]) < 0.1, f"seed {seed}: did not converge, final error {errors[-1]:.3f}"
    assert collisions == 0


@pytest.mark.parametrize("scenario", NAVIGATION + ["open", "maze"])
def test_released_code_profile_runs(scenario):
    import deform_env
    from deform_policies.deform import DeformConfig, DeformPolicy

    env = deform_env.parallel_env(scenario=scenario, num_robots=4, max_cycles=150)
    pol = DeformPolicy(DeformConfig.released_code())
    obs, _ = env.reset(seed=0)
    pol.reset(env.team_spec, seed=0)
    while env.agents:
        obs, *_ = env.step(pol.act(obs))
    assert pol.diagnostics["mpc_solves"] == 600
    assert pol.intended_formation()["leader"] in env.possible_agents


def test_expert_is_deterministic_and_reports_its_target():
    import deform_env
    from deform_policies.deform import DeformPolicy

    def run():
        env = deform_env.parallel_env(scenario="corridor", max_cycles=120)
        pol = DeformPolicy()
        obs, _ = env.reset(seed=3)
        pol.reset(env.team_spec, seed=3)
        acts = []
        while env.agents:
            a = pol.act(obs)
            acts.append(np.stack([a[k] for k in env.possible_agents]))
            obs, *_ = env.step(a)
        return np.array(acts), pol

    a1, pol = run()
    a2, _ = run()
    assert np.array_equal(a1, a2)
    tgt = pol.intended_formation()
    assert tgt["positions"].shape == (4, 2) and sorted(tgt["assignment"].values()) == [0, 1, 2, 3]
    assert set(pol.stage_times()) >= {"perception", "width", "assignment", "mpc", "total"}
