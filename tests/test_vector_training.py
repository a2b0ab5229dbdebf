"""VectorVecEnv (deform_train) is PettingZooVecEnv step for step; PPO on either engine learns the same model."""

import json

import numpy as np
import pytest

from deform_train.vec_env import PettingZooVecEnv, VectorVecEnv


@pytest.mark.parametrize("metrics", [True, False])
def test_vector_adapter_is_the_copies_adapter(metrics):
    kw = {"scenario": "random_corridor", "num_robots": 4, "max_cycles": 40}
    a, b = PettingZooVecEnv(kw, copies=3, seed=7), VectorVecEnv(kw, copies=3, seed=7, metrics=metrics)
    assert a.observation_space == b.observation_space and a.num_envs == b.num_envs == 12
    assert np.array_equal(a.reset(), b.reset())
    rng = np.random.default_rng(0)
    ended = 0
    for t in range(90):  # two whole episodes per world and the start of a third
        act = rng.uniform(-1, 1, (12, 2)).astype(np.float32)
        (oa, ra, da, ia), (ob, rb, db, ib) = a.step(act), b.step(act)
        assert np.array_equal(oa, ob) and np.array_equal(ra, rb) and ra.dtype == rb.dtype and np.array_equal(da, db), t
        for x, y in zip(ia, ib):
            assert x["TimeLimit.truncated"] == y["TimeLimit.truncated"]
            assert ("episode" in x) == ("episode" in y)
            if "episode" in x:
                ended += 1
                assert np.array_equal(x["terminal_observation"], y["terminal_observation"])
                if metrics:
                    assert list(x["episode"].items()) == list(y["episode"].items())
                else:
                    assert {k: x["episode"][k] for k in y["episode"]} == y["episode"]
    assert ended == 3 * 4 * 2


@pytest.mark.slow
def test_ppo_learns_the_same_model_on_either_engine(tmp_path):
    import numba
    import torch

    from deform_train.ppo import PPOSettings, train_ppo

    small = PPOSettings(n_steps=64, batch_size=128, n_epochs=2, net_arch=(16, 16))
    params = {}
    for engine in ("vector", "copies"):
        out = tmp_path / engine
        train_ppo("corridor", timesteps=512, seed=0, out=out, copies=2, checkpoint_every=0, progress_bar=False, settings=small, max_cycles=50, engine=engine)
        side = json.loads(out.with_suffix(".json").read_text())
        assert side["engine"] == engine
        # the vector engine on two threads (pymunk and the rays of the worlds shared among them)
        assert side["threads"] == (min(2, numba.config.NUMBA_NUM_THREADS) if engine == "vector" else None)
        from stable_baselines3 import PPO

        params[engine] = PPO.load(out.with_suffix(".zip"), device="cpu").policy.state_dict()
    assert all(torch.equal(params["vector"][k], params["copies"][k]) for k in params["copies"])
    with pytest.raises(ValueError, match="threads must be a whole number of at least 1"):
        train_ppo("corridor", timesteps=64, out=tmp_path / "x", threads=0)
    with pytest.raises(ValueError, match="engine='copies'"):
        train_ppo("corridor", timesteps=64, out=tmp_path / "x", subprocess=True, engine="vector")


def test_train_refuses_a_thread_count_below_one(tmp_path, capsys):
    from deform_lab.cli import main

    with pytest.raises(SystemExit) as e:
        main(["train", "ppo", "--threads", "0", "--out", str(tmp_path / "m")])
    assert e.value.code == 2 and "--threads: must be at least 1, got 0" in capsys.readouterr().err


def test_torch_threads_follow_the_ppo_phase(tmp_path):
    """deform train ppo: the vector engine's rollouts on one torch thread, the updates on torch's
    default count (TorchThreads); the sidecar records both, and bad counts are refused."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    from deform_train.ppo import PPOSettings, TorchThreads, build_ppo, train_ppo

    default = torch.get_num_threads()
    seen = []

    class Probe(BaseCallback):
        def _on_step(self) -> bool:
            seen.append(torch.get_num_threads())
            return True

    small = PPOSettings(n_steps=16, batch_size=64, n_epochs=1, net_arch=(8, 8))
    model = build_ppo(VectorVecEnv({"scenario": "corridor", "num_robots": 4, "max_cycles": 30}, copies=1, seed=0), small, seed=0)
    try:
        torch.set_num_threads(2)
        model.learn(3 * 64, callback=CallbackList([Probe(), TorchThreads(rollout=1, update=2)]))  # 3 rollouts of 16 x 4 slots
        assert len(seen) == 48 and set(seen) == {1} and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(default)
    out = tmp_path / "m"
    train_ppo("corridor", timesteps=64, seed=0, out=out, copies=1, checkpoint_every=0, progress_bar=False, settings=small, max_cycles=30)
    assert json.loads(out.with_suffix(".json").read_text())["torch_threads"] == {"rollout": 1, "update": default}
    assert torch.get_num_threads() == default  # the last phase was an update
    for bad in (0, 1.5):
        with pytest.raises(ValueError, match="update threads must be a whole number of at least 1"):
            TorchThreads(rollout=1, update=bad)
