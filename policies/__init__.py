"""Controllers that act through observations only, and the registry that names them.

``make_policy(key)`` accepts a registry key (see ``POLICIES``: the expert ``deform``, its
profiles and ablations, the baselines ``park``, ``quan``, ``convex-region``, ``orca``, and
``path-follower``, ``random``), ``sb3:PATH.zip`` (a trained stable-baselines3 model),
``pretrained:NAME`` (a shipped model, e.g. ``pretrained:corridor``) or
``"package.module:factory"`` for a user's own policy (any object with ``reset`` and ``act``).
"""

from __future__ import annotations

import importlib
from typing import Callable

from .base import FormationTarget, Policy
from .deform import DeformConfig, DeformPolicy
from .path_follower import PathFollower, PathFollowerConfig
from .random_policy import RandomPolicy

__all__ = [
    "Policy",
    "FormationTarget",
    "DeformPolicy",
    "DeformConfig",
    "PathFollower",
    "PathFollowerConfig",
    "RandomPolicy",
    "POLICIES",
    "make_policy",
]

def _baseline(module: str, cls: str) -> Callable[[], object]:
    """A lazy factory for a class of :mod:`baselines` (imported on first use)."""

    def make() -> object:
        return getattr(importlib.import_module(f"baselines.{module}"), cls)()

    make.__doc__ = f"baselines.{module}.{cls}()"
    return make


#: registry key -> factory
POLICIES: dict[str, Callable[[], object]] = {
    "deform": DeformPolicy,
    "deform-released": lambda: DeformPolicy(DeformConfig.released_code()),
    "deform-no-reconfig": lambda: DeformPolicy(DeformConfig.no_reconfiguration()),
    "deform-no-assign": lambda: DeformPolicy(DeformConfig.no_assignment()),
    "deform-no-refine": lambda: DeformPolicy(DeformConfig.no_refinement()),
    "park": _baseline("park", "ParkPolicy"),
    "quan": _baseline("quan", "QuanPolicy"),
    "convex-region": _baseline("convex_region", "ConvexRegionPolicy"),
    "orca": _baseline("orca", "OrcaPolicy"),
    "path-follower": PathFollower,
    "random": RandomPolicy,
}


def make_policy(key: str) -> object:
    """A new policy for a registry key or ``module:factory``.

    Raises:
        ValueError: unknown key, or a ``module:factory`` that cannot be imported.
    """
    if key in POLICIES:
        return POLICIES[key]()
    if key.startswith("sb3:"):
        from .learned import SB3Policy

        return SB3Policy(key[4:])
    if key.startswith("pretrained:"):
        from .learned import SB3Policy, pretrained_path

        return SB3Policy(pretrained_path(key[len("pretrained:") :]))
    if ":" in key:
        mod, _, attr = key.partition(":")
        try:
            factory = getattr(importlib.import_module(mod), attr)
        except (ImportError, AttributeError) as e:
            raise ValueError(f"policy {key!r}: cannot load {attr!r} from {mod!r}: {e}") from None
        pol = factory()
        for m in ("reset", "act"):
            if not callable(getattr(pol, m, None)):
                raise ValueError(f"policy {key!r}: the object has no {m}() method")
        return pol
    raise ValueError(f"unknown policy {key!r}; known: {', '.join(sorted(POLICIES))} (or 'sb3:PATH.zip', 'pretrained:NAME', 'module:factory')")
