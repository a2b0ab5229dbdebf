"""The same seed gives the same episode in two separate processes with different hash seeds,
for every shipped policy: the actions of a whole short episode, bit for bit."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from action_fingerprints import POLICIES


def episode_digests(keys: list[str]) -> dict[str, list]:
    """For each policy key: the sha256 of its actions over a whole 40-step narrowing episode
    (seed 11), the steps taken and the episode's mean path length."""
    import hashlib

    import numpy as np

    import deform_env
    from deform_env.rollout import RecordActions, rollout

    out = {}
    for key in keys:
        rec = RecordActions()
        ep = rollout(deform_env.parallel_env(scenario="narrowing", max_cycles=40), deform_env.make_policy(key), seed=11, hooks=[rec])
        h = hashlib.sha256(b"".join(np.ascontiguousarray(a, np.float32).tobytes() for a in rec.actions)).hexdigest()
        out[key] = [h, ep.steps, ep.metrics["mean_path_length"]]
    return out


_SCRIPT = "import json, sys\nfrom test_determinism_processes import episode_digests\nprint(json.dumps(episode_digests(sys.argv[1:])))\n"


def _start(hash_seed: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONHASHSEED": hash_seed}
    return subprocess.Popen([sys.executable, "-c", _SCRIPT, *POLICIES], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            cwd=Path(__file__).parent)


def _result(proc: subprocess.Popen) -> dict:
    try:
        out, err = proc.communicate(timeout=900)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == 0, err[-2000:]
    return json.loads(out.strip().splitlines()[-1])


@pytest.mark.slow
def test_every_shipped_policy_repeats_a_whole_episode_across_processes():
    """Two fresh processes with PYTHONHASHSEED 1 and 4242, run side by side."""
    procs = [_start("1"), _start("4242")]
    try:
        a, b = (_result(p) for p in procs)
    finally:  # neither is left running when the other failed
        for p in procs:
            if p.poll() is None:
                p.kill()
    assert set(a) == set(POLICIES)
    for key in POLICIES:
        assert a[key][1] == 40, f"{key}: the episode is 40 steps"
        assert a[key] == b[key], f"{key}: differs between processes"
