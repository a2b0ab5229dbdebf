"""Experiment: the mean action of several learned team policies (an ensemble of fits).

Run from the repository root with ``PYTHONPATH=docs/lab_notes/ensembles``, e.g.
``deform eval --policy ens:corridor3 ...``; the member models are in ``models/`` beside this file.
"""
from pathlib import Path

import numpy as np

from deform_env.policy import Policy
from deform_env.registry import make_policy

M = Path(__file__).resolve().parent / "models"


class Mean(Policy):
    def __init__(self, keys):
        self.keys = list(keys)
        self.members = [make_policy(k) for k in self.keys]

    def reset(self, spec, seed=None):
        for m in self.members:
            m.reset(spec, seed)

    def act(self, observations):
        outs = [m.act(observations) for m in self.members]
        return {a: np.mean([o[a] for o in outs], axis=0).astype(np.float32) for a in outs[0]}


def corridor3():
    return Mean(["pretrained:corridor", f"sb3:{M / 'c19.zip'}", f"sb3:{M / 'c19b.zip'}"])


def safe_corridor3():
    from deform_policies.safety import SafetyFilter
    return SafetyFilter(corridor3())


def general2():
    return Mean(["pretrained:general", f"sb3:{M / 'g19r1.zip'}"])


def safe_general2():
    from deform_policies.safety import SafetyFilter
    return SafetyFilter(general2())


def corridor2():
    return Mean(["pretrained:corridor", f"sb3:{M / 'c19.zip'}"])


def corridor2b():
    return Mean([f"sb3:{M / 'c19.zip'}", f"sb3:{M / 'c19b.zip'}"])
