"""RLlib multi-agent PPO (``deform train rllib``) and its loader ``rllib:DIR``.

RLlib pins gymnasium 1.2.2, so it lives in its own environment (``make rllib-venv``; ``make
test-rllib`` runs this file there, and CI does too); in the main environment these tests skip.
"""

from __future__ import annotations

import subprocess
import sys

import pytest


def _rllib_importable() -> bool:
    try:
        from ray.rllib.algorithms.ppo import PPOConfig  # noqa: F401
    except Exception:  # ImportError, or a dependency RLlib needs and the main environment lacks
        return False
    return True


pytestmark = pytest.mark.skipif(not _rllib_importable(), reason="RLlib is not importable here: it needs its own environment (make rllib-venv)")


@pytest.mark.slow
def test_one_iteration_trains_and_its_checkpoint_drives_the_team(tmp_path):
    import numpy as np

    import deform_env
    from deform_env.registry import make_policy
    from deform_env.rollout import RecordActions, rollout

    out = tmp_path / "rllib_corridor"
    cmd = [sys.executable, "-m", "deform_lab.cli", "train", "rllib", "--scenario", "corridor", "--iterations", "1", "--batch", "200",
           "--max-cycles", "50", "--workers", "1", "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    assert (out / "curve.csv").read_text().splitlines()[0].startswith("iteration,env_steps")
    pol = make_policy(f"rllib:{out}")
    rec = RecordActions(limit=10)
    rollout(deform_env.parallel_env(scenario="corridor", num_robots=4), pol, 900, hooks=[rec])
    acts = np.stack(rec.actions)
    assert acts.shape == (10, 4, 2) and np.all(np.abs(acts) <= 1.0)


def test_a_directory_without_a_checkpoint_is_refused(tmp_path):
    from deform_env.registry import make_policy

    with pytest.raises(ValueError, match="no RLlib checkpoint"):
        make_policy(f"rllib:{tmp_path}")
