"""Uniformly random actions, seeded (a sanity baseline)."""

from __future__ import annotations

import numpy as np

from deform_env.policy import Policy
from deform_env.spec import TeamSpec

__all__ = ["RandomPolicy"]


class RandomPolicy(Policy):
    """Every robot draws its action uniformly from ``[-1, 1]^2`` (seeded by ``reset``)."""

    def __init__(self) -> None:
        self.rng = np.random.default_rng(0)

    def reset(self, spec: TeamSpec, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {a: self.rng.uniform(-1.0, 1.0, 2).astype(np.float32) for a in observations}
