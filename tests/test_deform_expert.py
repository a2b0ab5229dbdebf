"""The DEFORM expert end to end (4 robots, seeds 0-4 or fewer; the many-seed behaviour claims
rest on the robustness sweep, ``benchmarks/expert_robustness.py``, not on these tests).

Each behaviour test runs its own episode through :func:`deform_env.rollout.rollout`, so
``pytest -n 2`` spreads the episodes over the cores.  If a seed fails, the assertion message
names the scenario and the seed and prints the episode's metrics; seeds are never dropped.
"""

from __future__ import annotations

import numpy as np
import pytest
from shared_episodes import shared_episode

import deform_env
from deform_env.formations import label_free_error
from deform_env.registry import make_policy
from deform_env.rollout import rollout
from deform_policies.deform import DeformConfig, DeformPolicy

SEEDS = [0, 1, 2, 3, 4]
NAVIGATION = ["corridor", "obstacle_rich", "narrowing"]


def _navigate(scenario: str, seed: int) -> dict:
    if (scenario, seed) == ("corridor", 0):  # the episode the fingerprints read too (shared_episodes.py)
        assert make_policy("deform").config == DeformPolicy().config
        shared = shared_episode("deform")
        return {**shared.metrics, "history": shared.formations, "diagnostics": shared.diagnostics}
    pol = DeformPolicy()
    ep = rollout(deform_env.parallel_env(scenario=scenario, num_robots=4), pol, seed)
    return {**ep.metrics, "history": ep.formations, "diagnostics": dict(pol.diagnostics)}


class _TriangleError:
    """Label-free error to the triangle each step; ends the run once it has stayed below 0.1 m for 5 s."""

    def __init__(self, pol: DeformPolicy) -> None:
        self.pol, self.errors = pol, []

    def on_step(self, env, step) -> bool:
        self.errors.append(label_free_error(env.world.positions, env.library["triangle"], self.pol.heading))
        return len(self.errors) > 50 and max(self.errors[-50:]) < 0.1


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS[:3])  # 20 seeds are in the robustness sweep (docs/results/robustness.md)
def test_corridor_reaches_the_goal_without_collisions_using_two_formations(seed):
    ep = _navigate("corridor", seed)
    assert ep["reached_goal"] and ep["collisions"] == 0, f"corridor seed {seed}: {ep}"
    assert len(set(ep["history"])) >= 2, f"corridor seed {seed} used only {ep['history']}"


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS[:1])  # 20 seeds are in the robustness sweep (docs/results/robustness.md)
def test_the_narrowing_is_passed_without_collisions(seed):
    """The narrowing; ``obstacle_rich`` end to end is
    ``test_expert_robustness.py::test_obstacle_rich_seeds_that_stalled_reach_the_goal`` (seeds 5
    and 10, the two that once stalled), so its episodes are not run twice."""
    ep = _navigate("narrowing", seed)
    assert ep["reached_goal"] and ep["collisions"] == 0, f"narrowing seed {seed}: {ep}"


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_open_space_converges_from_line_to_triangle(seed):
    pol = DeformPolicy(target_formation="triangle")
    watch = _TriangleError(pol)
    ep = rollout(deform_env.parallel_env(scenario="open", num_robots=4, max_cycles=600), pol, seed, hooks=[watch])
    errors = watch.errors
    assert errors[0] > 0.3  # it starts far from the triangle
    assert max(errors[-50:]) < 0.1, f"seed {seed}: did not converge, final error {errors[-1]:.3f}"
    assert ep.infos["robot_0"]["collision_count"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("scenario", NAVIGATION + ["open", "maze"])
def test_released_code_profile_runs(scenario):
    env = deform_env.parallel_env(scenario=scenario, num_robots=4, max_cycles=150)
    pol = DeformPolicy(DeformConfig.released_code())
    rollout(env, pol, seed=0)
    assert pol.diagnostics["mpc_solves"] == 600
    assert pol.intended_formation()["leader"] in env.possible_agents


@pytest.mark.slow
def test_expert_is_deterministic_and_reports_its_target():
    class Actions:
        def __init__(self):
            self.acts = []

        def on_step(self, env, step):
            self.acts.append(np.stack([step.actions[k] for k in env.possible_agents]))

    def run():
        pol, rec = DeformPolicy(), Actions()
        rollout(deform_env.parallel_env(scenario="corridor", max_cycles=120), pol, seed=3, hooks=[rec])
        return np.array(rec.acts), pol

    a1, pol = run()
    a2, _ = run()
    assert np.array_equal(a1, a2)
    tgt = pol.intended_formation()
    assert tgt["positions"].shape == (4, 2) and sorted(tgt["assignment"].values()) == [0, 1, 2, 3]
    assert set(pol.stage_times()) >= {"perception", "width", "assignment", "mpc", "total"}
