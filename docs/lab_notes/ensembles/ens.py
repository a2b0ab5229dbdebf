"""Experiment: the mean action of several learned team policies (an ensemble of fits).

Run from the repository root with ``PYTHONPATH=docs/lab_notes/ensembles``, e.g.
``deform eval --policy ens:corridor3 ...``.  The members are shipped now (``pretrained:corridor-1``
is the model this note calls ``pretrained:corridor``, ``corridor-2`` is ``c19``, ``corridor-3``
``c19b``; ``general-1`` is ``pretrained:general``, ``general-2`` ``g19r1``), and the ensembles
themselves are ``pretrained:corridor`` and ``pretrained:general``.
"""

import numpy as np

from deform_env.policy import Policy
from deform_env.registry import make_policy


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
    return Mean(["pretrained:corridor-1", "pretrained:corridor-2", "pretrained:corridor-3"])


def safe_corridor3():
    from deform_policies.safety import SafetyFilter
    return SafetyFilter(corridor3())


def general2():
    return Mean(["pretrained:general-1", "pretrained:general-2"])


def safe_general2():
    from deform_policies.safety import SafetyFilter
    return SafetyFilter(general2())


def corridor2():
    return Mean(["pretrained:corridor-1", "pretrained:corridor-2"])


def corridor2b():
    return Mean(["pretrained:corridor-2", "pretrained:corridor-3"])
