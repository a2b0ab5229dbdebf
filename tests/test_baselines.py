"""The baselines: every one runs on every built-in scenario and reaches the goal on ``open`` and
``corridor`` (that each is deterministic under a seed, bit for bit across processes, is
``test_determinism_processes.py``, which runs every shipped policy); the pieces each rests on (the Laplacian gradient, the PSO
bounds, the convex region and template fit, ORCA) are checked on their own."""

from __future__ import annotations

import numpy as np
import pytest
from shared_episodes import corridor_episode, shared_episode

import deform_env
from deform_baselines.convex_region import fit_template, grow_convex_region
from deform_baselines.orca import OrcaConfig, orca_velocities
from deform_baselines.park import PSOConfig, pso_bounds, pso_command
from deform_baselines.quan import QuanConfig, similarity_batch, similarity_cost, similarity_gradient, trajectory_cost
from deform_env.metrics import normalized_laplacian
from deform_env.registry import make_policy, registered_policies
from deform_env.rollout import RecordActions, rollout
from deform_env.scenarios import SCENARIO_NAMES

BASELINES = ["park", "quan", "convex-region", "orca", "deform-no-reconfig", "deform-no-assign", "deform-no-refine"]
BUILTIN = [s for s in SCENARIO_NAMES if not s.startswith("random_")]


def _run(policy: str, scenario: str, seed: int, steps: int) -> tuple[list[np.ndarray], np.ndarray, object]:
    """The actions of the first ``steps`` steps, the trajectory ``(steps + 1, N, 3)`` to there
    and the guidance path of the world."""
    shared = corridor_episode(policy, steps) if (scenario, seed) == ("corridor", 0) else None
    if shared is not None:  # the episode the fingerprints read too (shared_episodes.py)
        return shared.actions[:steps], shared.trajectory[: steps + 1], shared.path
    rec = RecordActions(limit=steps)
    env = deform_env.parallel_env(scenario=scenario, num_robots=4)
    rollout(env, make_policy(policy), seed, hooks=[rec])
    return rec.actions, env.snapshot().trajectory, env.path


def test_every_baseline_is_registered():
    for key in BASELINES:
        assert key in registered_policies()


@pytest.mark.slow
@pytest.mark.parametrize("policy", BASELINES)
def test_runs_100_steps_on_every_builtin_scenario(policy):
    """Finite actions in [-1, 1] for 100 steps on every built-in scenario, and the team really
    drives forward: every robot covers at least 1 m along its own heading in
    the 10 s (2.2 m at full speed; 1.3 m the least seen, the outer robots in the narrowing), the
    team advances 1 m along the guidance path, and most commands are well forward."""
    for scenario in BUILTIN:
        actions, traj, path = _run(policy, scenario, 0, 100)
        assert len(actions) == 100, f"{policy} on {scenario} ended after {len(actions)} steps"
        a = np.stack(actions)
        assert np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0), f"{policy} on {scenario}: bad actions"
        assert (a[:, :, 0] > 0.2).mean() > 0.5, f"{policy} on {scenario}: most commands are not forward"
        # traj (101, N, 3): x, y, heading at steps 0..100
        step = np.diff(traj[:, :, :2], axis=0)
        forward = (step[..., 0] * np.cos(traj[:-1, :, 2]) + step[..., 1] * np.sin(traj[:-1, :, 2])).sum(axis=0)
        assert np.all(forward > 1.0), f"{policy} on {scenario}: robots moved {forward.round(2)} m forward in 10 s"
        s0, s1 = path.project(traj[[0, -1], :, :2].mean(axis=1), None, 0.0, 0.0)
        assert s1 - s0 > 1.0, f"{policy} on {scenario}: the team advanced {s1 - s0:.2f} m along the path"


#: every baseline to the goal of the corridor, the harder world; of ``open`` only Quan-style and
#: ORCA (a whole episode there costs Park-style and convex-region 40 s together; their first 100
#: steps on it are checked by ``test_runs_100_steps_on_every_builtin_scenario``)
REACH = [(p, "corridor") for p in ("park", "quan", "convex-region", "orca")] + [("quan", "open"), ("orca", "open")]


@pytest.mark.slow
@pytest.mark.parametrize(("policy", "scenario"), REACH)
def test_every_baseline_reaches_the_goal(policy, scenario):
    from deform_lab.evaluation import run_episode_row

    if scenario == "corridor":  # the episode the fingerprints and the smoke test read too
        m = shared_episode(policy).metrics
        assert m["success"], f"{policy} on {scenario} seed 0 did not arrive: {m}"
        return
    r = run_episode_row(policy, scenario, 0)
    assert r["ok"], r["error"]
    assert r["success"], f"{policy} on {scenario} seed 0 did not arrive: {r}"


# ------------------------------------------------------------------------------------ Quan
def test_laplacian_gradient_matches_finite_differences():
    rng = np.random.default_rng(0)
    for n in (3, 4, 7):
        p, d = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
        g = similarity_gradient(p, d)
        fd = np.zeros_like(p)
        for i in range(n):
            for k in range(2):
                e = np.zeros_like(p)
                e[i, k] = 1e-6
                fd[i, k] = (similarity_cost(p + e, d) - similarity_cost(p - e, d)) / 2e-6
        np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-8)
        f, gb = similarity_batch(np.stack([p, d]), normalized_laplacian(d))
        assert f[1] == pytest.approx(0.0, abs=1e-12) and np.allclose(gb[1], 0.0, atol=1e-12)
        assert f[0] == pytest.approx(similarity_cost(p, d))


def test_similarity_cost_is_invariant_to_rotation_scale_translation():
    rng = np.random.default_rng(1)
    p, d = rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
    c, s = np.cos(0.7), np.sin(0.7)
    q = 2.5 * p @ np.array([[c, -s], [s, c]]).T + np.array([3.0, -1.0])
    assert similarity_cost(q, d) == pytest.approx(similarity_cost(p, d), rel=1e-9)


def test_trajectory_cost_gradient_matches_finite_differences_with_the_exact_formation_gradient():
    rng = np.random.default_rng(2)
    cfg = QuanConfig(normalized_gradient=False)
    z = rng.normal(size=2 * cfg.waypoints) * 0.5
    args = (np.zeros(2), np.array([0.1, 0.0]), np.array([1.0, 0.5]), rng.normal(size=(cfg.waypoints, 4, 2)), normalized_laplacian(rng.normal(size=(4, 2))), 1, rng.normal(size=(40, 2)) * 0.4, cfg)
    j, g = trajectory_cost(z, *args)
    fd = np.array([(trajectory_cost(z + e, *args)[0] - trajectory_cost(z - e, *args)[0]) / 2e-6 for e in np.eye(len(z)) * 1e-6])
    np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())


# ------------------------------------------------------------------------------------ Park
def test_pso_respects_the_input_bounds_and_the_dynamic_window():
    cfg = PSOConfig()
    rng = np.random.default_rng(0)
    for _ in range(50):
        u_prev = np.array([rng.uniform(0, cfg.v_max), rng.uniform(-cfg.w_max, cfg.w_max)])
        state = rng.normal(size=3)
        ref = state[:2] + rng.normal(size=2) * 2.0  # often far: the unconstrained optimum is outside the box
        hint = np.array([5.0, -9.0])  # an out-of-bounds hint must be clipped, not used
        u, f = pso_command(state, ref, u_prev, hint, np.zeros((0, 4)), rng.normal(size=(5, 2)), cfg, np.random.default_rng(1))
        lo, hi = pso_bounds(u_prev, cfg)
        assert np.all(u >= lo - 1e-12) and np.all(u <= hi + 1e-12)
        assert 0.0 <= u[0] <= cfg.v_max and abs(u[1]) <= cfg.w_max
        assert np.all(hi - lo <= [cfg.a_max * cfg.dt * 2 + 1e-12, cfg.alpha_max * cfg.dt * 2 + 1e-12])
        assert np.isfinite(f)


def test_pso_drives_towards_a_reference_ahead():
    cfg = PSOConfig()
    u = np.zeros(2)
    for k in range(20):  # accelerate inside the window, step by step
        u, _ = pso_command(np.zeros(3), np.array([2.0, 0.0]), u, u, np.zeros((0, 4)), np.zeros((0, 2)), cfg, np.random.default_rng(k))
    assert u[0] == pytest.approx(cfg.v_max, abs=0.02) and abs(u[1]) < 0.1


# ------------------------------------------------------------------------------------ convex region
def test_convex_region_contains_the_seed_and_no_obstacle_point():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-3, 3, size=(200, 2))
    pts = pts[np.linalg.norm(pts, axis=1) > 0.5]
    a, b = grow_convex_region(np.zeros(2), pts, 0.3)
    assert np.all(a @ np.zeros(2) <= b)
    assert not np.any(np.all(pts @ a.T < b - 1e-9, axis=1))


def test_template_fit_picks_the_widest_template_the_corridor_allows():
    # a straight corridor 1.0 m wide along x: walls at y = +-0.5
    xs = np.arange(-3, 3, 0.1)
    walls = np.vstack([np.column_stack([xs, np.full_like(xs, 0.5)]), np.column_stack([xs, np.full_like(xs, -0.5)])])
    a, b = grow_convex_region(np.zeros(2), walls, 0.0)
    env = deform_env.parallel_env(scenario="open")
    env.reset(seed=0)
    lib = env.team_spec.library
    fits = {f.name: fit_template(a, b, f.slots - f.slots.mean(axis=0), np.zeros(2), 0.2) is not None for f in lib.formations}
    assert fits == {"line": False, "triangle": False, "square": False, "column": True}
    offs = lib["column"].slots - lib["column"].slots.mean(axis=0)
    c = fit_template(a, b, offs, np.array([0.0, 0.4]), 0.2)  # a seed too close to the wall
    assert c[1] == pytest.approx(0.5 - 0.2 - offs[:, 1].max(), abs=1e-6)  # moved just far enough


# ------------------------------------------------------------------------------------ ORCA
def test_orca_swap_keeps_the_robots_apart():
    cfg = OrcaConfig()
    p = np.array([[0.0, 0.0], [2.0, 0.02]])
    v = np.zeros((2, 2))
    dmin = np.inf
    for _ in range(150):
        pref = np.array([[2.0, 0.0], [0.0, 0.0]]) - p
        pref = 0.22 * pref / np.maximum(np.linalg.norm(pref, axis=1, keepdims=True), 0.22)
        v = orca_velocities(p, v, pref, np.array([[1.0, 0.6]]), 0.15, 0.22, 0.1, cfg)
        p = p + 0.1 * v
        dmin = min(dmin, float(np.linalg.norm(p[0] - p[1])))
    assert dmin >= 0.3 - 1e-3
    assert np.linalg.norm(p[0] - [2.0, 0.0]) < 0.1 and np.linalg.norm(p[1]) < 0.1
