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

_SCRIPT = """
import hashlib, json, sys
import numpy as np
import deform_env
from deform_env.rollout import RecordActions, rollout
out = {}
for key in sys.argv[1:]:
    rec = RecordActions()
    ep = rollout(deform_env.parallel_env(scenario="narrowing", max_cycles=40), deform_env.make_policy(key), seed=11, hooks=[rec])
    h = hashlib.sha256(b"".join(np.ascontiguousarray(a, np.float32).tobytes() for a in rec.actions)).hexdigest()
    out[key] = [h, ep.steps, ep.metrics["mean_path_length"]]
print(json.dumps(out))
"""


def _run(hash_seed: str) -> dict:
    env = {**os.environ, "PYTHONHASHSEED": hash_seed}
    out = subprocess.run([sys.executable, "-c", _SCRIPT, *POLICIES], capture_output=True, text=True, env=env, check=True,
                         cwd=Path(__file__).parent, timeout=900).stdout
    return json.loads(out.strip().splitlines()[-1])


@pytest.mark.slow
def test_every_shipped_policy_repeats_a_whole_episode_across_processes():
    a, b = _run("1"), _run("4242")
    assert set(a) == set(POLICIES)
    for key in POLICIES:
        assert a[key][1] == 40, f"{key}: the episode is 40 steps"
        assert a[key] == b[key], f"{key}: differs between processes"
