"""The robots' MPCs solved in helper processes (``MPCConfig.workers``) give the same commands."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import deform_env
from deform_env.rollout import RecordActions, rollout
from deform_policies.deform import DeformConfig, DeformPolicy


def _actions(workers: int, steps: int = 60) -> tuple[np.ndarray, dict]:
    c = DeformConfig()
    pol = DeformPolicy(replace(c, mpc=replace(c.mpc, workers=workers)))
    rec = RecordActions(limit=steps)
    rollout(deform_env.parallel_env(scenario="obstacle_rich", num_robots=5), pol, 3, hooks=[rec])
    diag = dict(pol.diagnostics)
    pol.controller.close()
    return np.stack(rec.actions), diag


@pytest.mark.slow
def test_two_processes_give_the_commands_of_one_bit_for_bit():
    a1, d1 = _actions(1)
    a2, d2 = _actions(2)
    assert a1.tobytes() == a2.tobytes()
    assert d1["mpc_solves"] == d2["mpc_solves"] == 5 * len(a1)


def test_workers_below_one_are_refused():
    c = DeformConfig()
    env = deform_env.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="MPCConfig.workers"):
        DeformPolicy(replace(c, mpc=replace(c.mpc, workers=0))).reset(env.team_spec)
