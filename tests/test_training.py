"""Training: the parameter-sharing VecEnv adapter, PPO, behaviour cloning, DAgger, the
single-learner Gymnasium view and trained models as policies (all real SB3 / torch runs, kept
to a few thousand steps)."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from shared_episodes import shared

import deform_env
from deform_lab.single_learner import SingleLearnerEnv
from deform_policies.features import ego_features, feature_size
from deform_train.imitation import Demonstrations, action_error, behaviour_clone, collect_demonstrations, dagger
from deform_train.ppo import PPOSettings, build_ppo, train_ppo
from deform_train.vec_env import PettingZooVecEnv, make_vec_env

pytestmark = pytest.mark.slow  # training: left out by `make test-fast`

SMALL = PPOSettings(n_steps=128, batch_size=256, n_epochs=2, net_arch=(32, 32))


def _rollout(venv: PettingZooVecEnv, steps: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = [venv.reset()]
    for _ in range(steps):
        obs, rew, done, infos = venv.step(rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32))
        out += [obs, rew, done.astype(float)]
    return out


def test_adapter_slots_spaces_and_auto_reset():
    venv = make_vec_env("corridor", copies=2, seed=0, max_cycles=20)
    assert venv.num_envs == 8 and venv.observation_space.shape == (feature_size(venv.team_spec()),)
    obs = venv.reset()
    assert obs.shape == (8, venv.observation_space.shape[0]) and obs.dtype == np.float32
    for _k in range(20):
        obs, rew, done, infos = venv.step(np.zeros((8, 2), np.float32))
    assert done.all() and all("terminal_observation" in i and i["TimeLimit.truncated"] for i in infos)
    assert infos[0]["episode"]["l"] == 20
    with pytest.raises(ValueError, match=r"shape \(8, 2\)"):
        venv.step(np.zeros((4, 2)))
    venv.close()


def test_seeding_the_adapter_twice_gives_identical_rollouts():
    a = _rollout(make_vec_env("random_corridor", copies=2, seed=7, max_cycles=30), 70, 1)
    b = make_vec_env("random_corridor", copies=2, seed=None, max_cycles=30)
    b.seed(7)
    b = _rollout(b, 70, 1)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    c = _rollout(make_vec_env("random_corridor", copies=2, seed=8, max_cycles=30), 70, 1)
    assert not np.array_equal(a[0], c[0])


def test_subprocess_copies_match_in_process_copies():
    a = _rollout(make_vec_env("corridor", copies=2, seed=3, max_cycles=25), 40, 2)
    venv = make_vec_env("corridor", copies=2, seed=3, max_cycles=25, subprocess=True)
    try:
        b = _rollout(venv, 40, 2)
    finally:
        venv.close()
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_features_are_ego_centric_and_scaled():
    env = deform_env.parallel_env(scenario="open")
    obs, _ = env.reset(seed=0)
    spec = env.team_spec
    f = ego_features(spec, np.stack([obs[a] for a in spec.agents]))
    assert f.shape == (4, feature_size(spec)) and np.all(np.abs(f) <= 1.5)
    np.testing.assert_array_equal(f[:, -4:], np.eye(4))


def test_a_short_ppo_run_finishes_and_saves(tmp_path):
    out = tmp_path / "ppo_small"
    path = train_ppo("corridor", timesteps=2048, seed=0, out=out, copies=1, checkpoint_every=1024, progress_bar=False, settings=SMALL, max_cycles=100)
    assert path.exists() and path.suffix == ".zip"
    info = json.loads(out.with_suffix(".json").read_text())
    assert info["timesteps"] >= 2048 and info["features"] == "ego-v1" and info["seed"] == 0
    assert (tmp_path / "ppo_small_curve.csv").read_text().count("\n") >= 2
    assert list((tmp_path / "ppo_small_checkpoints").glob("*.zip"))


def test_save_load_gives_identical_deterministic_actions(tmp_path):
    from stable_baselines3 import PPO

    from deform_policies import make_policy

    venv = make_vec_env("corridor", copies=1, seed=0, max_cycles=50)
    model = build_ppo(venv, SMALL, seed=1)
    model.learn(512)
    model.save(tmp_path / "m.zip")
    venv.seed(0)
    obs = venv.reset()
    a1, _ = model.predict(obs, deterministic=True)
    a2, _ = PPO.load(tmp_path / "m.zip", device="cpu").predict(obs, deterministic=True)
    np.testing.assert_array_equal(a1, a2)
    # the same through the Policy loader, on the env's raw observations
    env = deform_env.parallel_env(scenario="corridor")
    raw, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="no sidecar m.json names its feature map"):
        make_policy(f"sb3:{tmp_path / 'm.zip'}")
    (tmp_path / "m.json").write_text(json.dumps({"features": "ego-v0"}))
    with pytest.raises(ValueError, match="trained on features 'ego-v0'"):
        make_policy(f"sb3:{tmp_path / 'm.zip'}")
    (tmp_path / "m.json").write_text(json.dumps({"features": "ego-v1"}))
    pol = make_policy(f"sb3:{tmp_path / 'm.zip'}")
    pol.reset(env.team_spec, seed=0)
    acts = pol.act(raw)
    # the loader computes the mean action in numpy (NumpyActor): SB3's action to float32 rounding
    np.testing.assert_allclose(np.stack([acts[a] for a in env.team_spec.agents]), np.clip(a1, -1, 1), atol=1e-6)
    with pytest.raises(ValueError, match="no model file"):
        make_policy(f"sb3:{tmp_path / 'missing.zip'}")


def test_sb3_policy_runs_through_evaluate(tmp_path):
    from deform_lab.evaluation import evaluate

    venv = make_vec_env("corridor", copies=1, seed=0)
    build_ppo(venv, SMALL, seed=0).save(tmp_path / "m.zip")
    (tmp_path / "m.json").write_text(json.dumps({"features": "ego-v1"}))
    rows = evaluate([f"sb3:{tmp_path / 'm.zip'}"], ["corridor"], [0, 1], workers=1, max_cycles=60, progress=False)
    assert [r["ok"] for r in rows] == [True, True], rows[0].get("error")
    assert rows[0]["truncated"] and rows[0]["time"] == pytest.approx(6.0)


def test_sb3_policy_rejects_a_team_it_was_not_trained_for(tmp_path):
    from deform_policies import make_policy

    build_ppo(make_vec_env("corridor", copies=1, seed=0), SMALL, seed=0).save(tmp_path / "m.zip")
    (tmp_path / "m.json").write_text(json.dumps({"features": "ego-v1"}))
    env = deform_env.parallel_env(scenario="corridor", num_robots=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="features"):
        make_policy(f"sb3:{tmp_path / 'm.zip'}").reset(env.team_spec)


@pytest.fixture(scope="session")
def demos():
    # made once in the session (shared_episodes.shared), not per module: the suite runs its
    # tests longest first, so this module's tests are not back to back, and a module-scoped
    # fixture would be made again for each of them (about 11 s each time).  In this process
    # (workers=1): under pytest -n 2 the other core runs another test, and two worker
    # processes would cost their start-up and import time on top
    def make():
        train = collect_demonstrations(["corridor"], [0, 1], max_cycles=250, workers=1)
        held_out = collect_demonstrations(["corridor"], [5], max_cycles=250, workers=1)
        return train, held_out

    return shared("demonstrations|corridor|0,1|5|250", make)  # one collection for both workers


def test_behaviour_cloning_lowers_the_held_out_action_error(demos):
    train, held_out = demos
    model = build_ppo(make_vec_env("corridor", copies=1, seed=0), PPOSettings(), seed=0)
    before = action_error(model, held_out)
    losses = behaviour_clone(model, train, epochs=15, seed=0)
    after = action_error(model, held_out)
    assert losses[-1] < losses[0]
    assert after < 0.25 * before, (before, after)


def test_dagger_adds_expert_labelled_learner_data(demos):
    train, _ = demos
    model = build_ppo(make_vec_env("corridor", copies=1, seed=0), SMALL, seed=0)
    behaviour_clone(model, train, epochs=3, seed=0)
    model, data, history = dagger(model, train, ["corridor"], rounds=1, episodes_per_round=1, epochs=1, workers=1, max_cycles=40, log=lambda *_: None)
    assert data.samples == train.samples + 40 * 4
    assert history[0]["round"] == 1 and 0 < history[0]["beta"] < 1
    assert np.all(np.abs(data["actions"]) <= 1.0)


class _Forward:
    """A stand-in learner that drives every robot straight ahead at full speed."""

    def predict(self, f, deterministic=True):
        return np.tile(np.array([1.0, 0.0], np.float32), (len(f), 1)), None


#: a wall 1 m ahead of the team, across its whole line (the way round it is north or south)
WALL_AHEAD = {
    "name": "wall_ahead",
    "bounds": [[-2.0, -3.5], [6.0, 3.5]],
    "obstacles": [{"kind": "wall", "a": [1.0, -2.2], "b": [1.0, 2.2], "thickness": 0.1}],
    "team": {"num_robots": 4, "start": [0.0, 0.0], "heading_deg": 0.0, "formation": "line"},
    "goal": [5.0, 0.0],
    "max_cycles": 60,
}


def test_dagger_safe_rounds_drive_the_learner_through_the_filter():
    """``safe``: the learner's actions go through the safety filter (the expert still labels
    every step); a learner driving straight at a wall hits it without the filter, not with it."""
    from deform_env.registry import make_policy
    from deform_env.rollout import rollout
    from deform_train.imitation import DAggerMixture

    def run(safe: bool):
        mix = DAggerMixture(_Forward(), make_policy("deform"), beta=0.0, safe=safe)
        return rollout(deform_env.parallel_env(scenario=WALL_AHEAD, num_robots=4), mix, 0), mix

    ep_raw, _ = run(False)
    ep_safe, mix = run(True)
    assert ep_raw.metrics["collisions"] > 0, "the stand-in learner no longer reaches the wall"
    assert ep_safe.metrics["collisions"] == 0 and mix.filter.diagnostics["filtered"] > 0, (ep_safe.metrics, mix.filter.diagnostics)
    assert len(mix.labels) == ep_safe.steps == 60 and np.all(np.abs(np.concatenate(mix.labels)) <= 1.0)


def test_demonstrations_concat_keeps_episodes_apart():
    a = Demonstrations(features=np.zeros((3, 2), np.float32), actions=np.zeros((3, 2), np.float32), episode=np.array([0, 0, 1]))
    c = Demonstrations.concat([a, a])
    assert c.samples == 6 and list(c["episode"]) == [0, 0, 1, 2, 2, 3]


def test_single_learner_view_passes_check_env():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("deform_env/CorridorSingle-v0", max_cycles=40)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(gym.make("deform_env/CorridorSingle-v0", max_cycles=40).unwrapped)
    obs, _ = env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.zeros(2, np.float32))
    assert info["expert_action"].shape == (2,) and np.all(np.abs(info["expert_action"]) <= 1)
    with pytest.raises(ValueError, match="learner 'robot_9'"):
        SingleLearnerEnv(learner="robot_9")


def test_single_learner_episode_is_deterministic():
    def run():
        env = gym.make("deform_env/CorridorSingle-v0", max_cycles=30, features=True)
        obs, _ = env.reset(seed=4)
        out = [obs]
        for _ in range(30):
            obs, *_ = env.step(np.full(2, 0.3, np.float32))
            out.append(obs)
        return np.stack(out)

    np.testing.assert_array_equal(run(), run())


def test_supersuit_route_trains_a_few_hundred_steps():
    import supersuit as ss
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed

    set_random_seed(0)
    env = deform_env.parallel_env(scenario="corridor", max_cycles=100)
    env.reset(seed=0)  # SuperSuit's vector env has no seed(): seed the env itself first
    venv = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), 1, num_cpus=0, base_class="stable_baselines3")
    assert venv.num_envs == 4
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=128, n_epochs=1, device="cpu")
    model.learn(384)
    assert model.num_timesteps >= 384


@pytest.mark.parametrize("name, scenario, seed, within_s", [("corridor", "corridor", 0, 80.0), ("general", "random_forest", 1, None)])
def test_the_shipped_models_load_and_reach_the_goal(name, scenario, seed, within_s):
    """Each shipped ensemble loads by its key and, on its own (no filter), brings the team to the
    goal on a seed of its training distribution (corridor seed 0, random_forest seed 1); the
    corridor in time.  A team driven straight at the middle speed, the zero action, takes 99.5 s
    in the corridor and does not reach the forest's goal at all.  The corridor ensemble arrived
    at 74.5 s with the Haswell OpenBLAS kernel, the general one at 175.3 s (its actions depend on
    the last bits of a BLAS product, and the episode is long, so for the forest only the arrival
    is asserted).  The ensemble's sidecar and every member's say how each was made."""
    from deform_policies import make_policy
    from deform_policies.encoders import TeamEncoder
    from deform_policies.learned import pretrained_info, pretrained_path

    info = pretrained_info(name)
    assert info["command"] and "seed" in info and info["data"] and info["features"] == "ego-v1" and info["members"]
    for member in info["members"]:
        path = pretrained_path(member)
        assert path.stat().st_size < 5 * 1024 * 1024
        side = pretrained_info(member)
        assert side["command"] and isinstance(side["seed"], int) and side["data"] and side["features"] == "ego-v1" and side["member_of"] == name
        assert side["wall_s_total"] > 0
    assert info["wall_s_total"] == sum(pretrained_info(m)["wall_s_total"] for m in info["members"])
    pol = make_policy(f"pretrained:{name}")
    assert [m.path.stem for m in pol.members] == info["members"]
    assert all(isinstance(m.model.policy.features_extractor, TeamEncoder) for m in pol.members)
    ep = deform_env.rollout(deform_env.parallel_env(scenario=scenario), pol, seed=seed)
    assert ep.metrics["reached_goal"] and (within_s is None or ep.metrics["time"] < within_s), ep.metrics


def test_an_unknown_pretrained_model_is_refused():
    from deform_policies import make_policy

    with pytest.raises(ValueError, match="no pretrained model 'nope'"):
        make_policy("pretrained:nope")


def test_dagger_keeps_its_data_on_disk_and_resumes_from_it(demos, tmp_path):
    from deform_train.imitation import DemonstrationStore

    train, _ = demos
    store = DemonstrationStore(tmp_path / "data")
    model = build_ppo(make_vec_env("corridor", copies=1, seed=0), SMALL, seed=0)
    _, data, history = dagger(model, train, ["corridor"], rounds=2, episodes_per_round=1, epochs=1, workers=1, max_cycles=30, log=lambda *_: None, store=store)
    assert store.parts() == ["round_001", "round_002"] and not any(h["reused"] for h in history)
    again = build_ppo(make_vec_env("corridor", copies=1, seed=0), SMALL, seed=0)
    _, data2, history2 = dagger(again, train, ["corridor"], rounds=2, episodes_per_round=1, epochs=1, workers=1, max_cycles=30, log=lambda *_: None, store=store)
    assert all(h["reused"] for h in history2)
    assert data2["features"].tobytes() == data["features"].tobytes() and data2["actions"].tobytes() == data["actions"].tobytes()


def test_the_beta_schedules():
    from deform_train.imitation import beta_schedule

    assert [beta_schedule("exponential", 0.5, r, 3) for r in (1, 2, 3)] == [0.5, 0.25, 0.125]
    assert [beta_schedule("linear", 0.6, r, 4) for r in (1, 2, 3, 4)] == pytest.approx([0.6, 0.4, 0.2, 0.0])
    assert beta_schedule("constant", 0.3, 5, 9) == 0.3 and beta_schedule("none", 0.9, 1, 2) == 0.0
    with pytest.raises(ValueError, match="beta schedule"):
        beta_schedule("cosine", 0.5, 1, 2)


def test_no_training_or_labelling_seed_is_an_evaluation_seed():
    """Seeds 900-999 are held out: DAgger's learner seeds stay clear of them for any run seed,
    round and episode the CLI allows, and the demonstration and PPO seeds are checked."""
    from deform_train.imitation import collect_demonstrations
    from deform_train.ppo import train_ppo
    from deform_train.seeds import EVALUATION_SEEDS, dagger_seed

    used = {dagger_seed(s, r, k) for s in range(0, 20) for r in range(1, 30) for k in range(0, 1000, 7)}
    assert not used & set(EVALUATION_SEEDS) and min(used) >= 1000
    assert len(used) == 20 * 29 * len(range(0, 1000, 7))  # no two episodes share a seed
    with pytest.raises(ValueError, match="evaluation seeds"):
        collect_demonstrations(["corridor"], range(895, 905), workers=1)
    with pytest.raises(ValueError, match="evaluation seeds"):
        train_ppo("corridor", 10, seed=899, copies=4)


def test_the_fit_s_learning_rate_falls_to_lr_final_by_the_last_batch(monkeypatch):
    import torch as th

    rng = np.random.default_rng(0)
    model = build_ppo(make_vec_env("corridor", copies=1, seed=0), PPOSettings(), seed=0)
    f = model.observation_space.shape[0]
    demos = Demonstrations(features=rng.uniform(-1, 1, (100, f)).astype(np.float32), actions=rng.uniform(-1, 1, (100, 2)).astype(np.float32),
                           episode=np.zeros(100, int))
    seen: list[float] = []
    step = th.optim.Adam.step

    def record(self, *a, **k):
        seen.append(self.param_groups[0]["lr"])
        return step(self, *a, **k)

    monkeypatch.setattr(th.optim.Adam, "step", record)
    behaviour_clone(model, demos, epochs=2, batch_size=30, lr=1e-3, lr_final=1e-4)  # 4 batches per epoch
    np.testing.assert_allclose(seen, np.linspace(1e-3, 1e-4, 8))
    seen.clear()
    behaviour_clone(model, demos, epochs=1, batch_size=30)
    assert seen == [1e-3] * 4  # constant by default
    with pytest.raises(ValueError, match="lr_final"):
        behaviour_clone(model, demos, epochs=1, lr=1e-3, lr_final=1e-2)
