"""The one episode loop, the Policy contract, the policy registry and the action mapping."""

from __future__ import annotations

import numpy as np
import pytest
from frame_checks import assert_robots_drawn, below_hud

import deform_env
from deform_env.actions import action_to_command, command_to_action
from deform_env.registry import make_policy, registered_policies
from deform_env.rollout import RecordTeam, RenderFrames, rollout


class Forward(deform_env.Policy):
    """Drive straight at a third of full speed; counts its calls."""

    def reset(self, spec, seed=None):
        self.spec, self.calls = spec, 0

    def act(self, observations):
        self.calls += 1
        return {a: np.array([-1 / 3, 0.0], np.float32) for a in observations}


def test_rollout_equals_the_hand_written_loop():
    env = deform_env.parallel_env(scenario="corridor", max_cycles=40)
    pol = make_policy("path-follower")
    obs, _ = env.reset(seed=3)
    pol.reset(env.team_spec, seed=3)
    while env.agents:
        obs, _, _, _, infos = env.step(pol.act(obs))
    want = infos["robot_0"]["episode"]
    ep = rollout(deform_env.parallel_env(scenario="corridor", max_cycles=40), make_policy("path-follower"), seed=3)
    assert ep.ended and ep.steps == 40 and len(ep.policy_s) == 40
    assert ep.metrics["time"] == want["time"] and ep.metrics["mean_path_length"] == want["mean_path_length"]
    assert "r" not in ep.metrics and ep.formations == want["formations"] and ep.policy_formations is None


def test_hooks_record_render_and_stop():
    env = deform_env.parallel_env(scenario="open", max_cycles=30, render_mode="rgb_array")
    rec, frames = RecordTeam(), RenderFrames(every=10)

    class StopAt12:
        def on_step(self, env, step):
            return step.index == 12

    pol = Forward()
    ep = rollout(env, pol, seed=0, hooks=[rec, frames, StopAt12()])
    assert not ep.ended and ep.steps == 12 and pol.calls == 12 and ep.metrics == {}
    d = rec.arrays()
    assert d["obs"].shape == (12 * 4, env.layout.size) and d["actions"].shape == (48, 2) and list(d["index"][:4]) == [0, 1, 2, 3]
    assert len(frames.frames) == 2 and frames.frames[0].ndim == 3  # steps 1 and 11
    traj = env.snapshot().trajectory  # the world camera's view is the same in every frame
    for frame, k in zip(frames.frames, (1, 11)):
        assert_robots_drawn(frame, env.renderer, traj[k, :, :2], env.robot.radius)
    assert np.any(below_hud(frames.frames[0]) != below_hud(frames.frames[1]))  # the team moved between them


def test_the_policy_base_class_has_the_optional_defaults():
    p = Forward()
    assert p.intended_formation() is None and p.formation_history() is None
    with pytest.raises(NotImplementedError):
        deform_env.Policy().act({})


def test_registry_lists_every_shipped_policy_without_importing_it():
    keys = set(registered_policies())
    assert {"deform", "deform-released", "park", "quan", "convex-region", "orca", "path-follower", "random"} <= keys
    assert all(":" in e.entry_point for e in registered_policies().values())


def test_registry_errors_name_what_was_wrong():
    with pytest.raises(ValueError, match="unknown policy 'nope'.*known: .*deform"):
        make_policy("nope")
    with pytest.raises(ValueError, match="policy 'random' does not take the option.*target_formation"):
        make_policy("random", target_formation="triangle")
    with pytest.raises(ValueError, match="cannot load"):
        make_policy("no_such_module:factory")
    with pytest.raises(ValueError, match="unknown DEFORM profile"):
        deform_env.registry.load_entry_point("deform_policies.deform:DeformPolicy.from_profile")("bogus")
    assert make_policy("park", target_formation="triangle").target_formation == "triangle"


def test_action_mapping_is_affine_clipped_and_inverted():
    v, w = action_to_command(np.array([[-1.0, -1.0], [0.0, 0.5], [1.0, 1.0], [3.0, -7.0]]), 0.22, 1.5)
    np.testing.assert_allclose(v, [0.0, 0.11, 0.22, 0.22])
    np.testing.assert_allclose(w, [-1.5, 0.75, 1.5, -1.5])
    a = command_to_action(np.array([0.0, 0.11, 0.3]), np.array([-2.0, 0.75, 0.0]), 0.22, 1.5)
    np.testing.assert_allclose(a, [[-1.0, -1.0], [0.0, 0.5], [1.0, 0.0]], atol=1e-7)
    assert a.dtype == np.float32


def test_the_env_drives_with_the_action_mapping():
    """A robot commanded a[0] = 0 moves at v_max / 2: the env uses the one mapping."""
    env = deform_env.parallel_env(scenario="open", start_noise=0.0, heading_noise_deg=0.0)
    env.reset(seed=0)
    p0 = env.world.positions.copy()
    for _ in range(10):
        env.step({a: np.array([0.0, 0.0]) for a in env.agents})
    speed = np.linalg.norm(env.world.positions - p0, axis=1) / (10 * env.physics_config.dt)
    np.testing.assert_allclose(speed, action_to_command(np.zeros(2), env.robot.v_max, env.robot.w_max)[0], rtol=0.05)
    assert env.team_spec.command_from_action(np.array([0.0, 0.2]))[1] == pytest.approx(0.2 * env.robot.w_max)


def test_the_renderer_draws_a_snapshot_not_the_env():
    env = deform_env.parallel_env(scenario="corridor", render_mode="rgb_array")
    env.reset(seed=0)
    snap = env.snapshot()
    assert snap.positions.shape == (4, 2) and snap.trajectory.shape == (1, 4, 3) and snap.intended is None
    from deform_env.rendering import Renderer

    renderer = Renderer("rgb_array")
    frame = renderer.render(snap)
    assert frame.dtype == np.uint8 and frame.ndim == 3
    assert_robots_drawn(frame, renderer, snap.positions, snap.radius)
    env.set_intended_formation(env.world.positions + 0.5)
    assert env.snapshot().intended is not None


def test_the_policy_listing_names_every_prefix_and_shipped_model(capsys):
    from deform_lab.cli import main

    assert main(["policies"]) == 0
    out = capsys.readouterr().out
    for form in ("deform ", "sb3:PATH.zip", "pretrained:NAME", "safe:KEY", "rllib:DIR", "pretrained:corridor", "pretrained:general", "module:factory"):
        assert form in out, form
    with pytest.raises(ValueError, match="'safe:KEY'.*'rllib:DIR'"):
        make_policy("nope")
