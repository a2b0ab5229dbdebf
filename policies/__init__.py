"""Controllers that act through observations and the team broadcast only (``deform_policies``).

This is the controllers layer, installed as ``deform_policies`` from the ``policies/`` folder.
It builds on :mod:`deform_env` and nothing above it.

* :class:`DeformPolicy` — the DEFORM expert (:mod:`deform_policies.deform`);
* :class:`PathFollower`, :class:`RandomPolicy` — reference controllers;
* :class:`~deform_policies.learned.SB3Policy` — a trained model as a team policy;
* :mod:`deform_policies.common` — the parts every controller shares;
* :mod:`deform_policies.features` — the learner's ego-centric input.

Every shipped policy has a registry key (``deform_env.make_policy("deform")``); see
:mod:`deform_env.registry`.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

from deform_env.policy import FormationTarget, Policy
from deform_env.registry import make_policy, registered_policies

if TYPE_CHECKING:
    from .deform import DeformConfig, DeformPolicy
    from .path_follower import PathFollower, PathFollowerConfig
    from .random_policy import RandomPolicy

#: the classes named here, imported when first used (PEP 562): a process that runs only the
#: path follower does not load the expert and its solvers (POT, CasADi: about a second)
_LAZY = {
    "DeformConfig": ".deform",
    "DeformPolicy": ".deform",
    "PathFollower": ".path_follower",
    "PathFollowerConfig": ".path_follower",
    "RandomPolicy": ".random_policy",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = [
    "Policy",
    "FormationTarget",
    "DeformPolicy",
    "DeformConfig",
    "PathFollower",
    "PathFollowerConfig",
    "RandomPolicy",
    "make_policy",
    "registered_policies",
]


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
