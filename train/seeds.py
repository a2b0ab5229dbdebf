"""Which seeds training may use: seeds 900-999 of every scenario are kept for evaluation.

Every seed a training, demonstration or labelling episode runs with goes through
:func:`check_training_seeds`, so a held-out evaluation (``deform eval --seed-start 900``) never
sees a world the learner was trained or labelled on.  DAgger's learner episodes use seeds from
:data:`DAGGER_SEED_BASE` up (:func:`dagger_seed`).
"""

from __future__ import annotations

from collections.abc import Iterable

__all__ = ["EVALUATION_SEEDS", "DAGGER_SEED_BASE", "check_training_seeds", "dagger_seed"]

#: kept for evaluation in every scenario: never trained or labelled on
EVALUATION_SEEDS = range(900, 1000)
#: DAgger's learner episodes use seeds from here up (above the evaluation seeds)
DAGGER_SEED_BASE = 10_000


def check_training_seeds(seeds: Iterable[int], what: str = "training") -> list[int]:
    """The seeds as a list; ValueError naming them if any is an evaluation seed (900-999)."""
    seeds = [int(k) for k in seeds]
    bad = sorted({k for k in seeds if k in EVALUATION_SEEDS})
    if bad:
        shown = ", ".join(map(str, bad[:8])) + (" ..." if len(bad) > 8 else "")
        raise ValueError(f"{what} seeds {shown} are evaluation seeds ({EVALUATION_SEEDS.start}-{EVALUATION_SEEDS.stop - 1}); use seeds below {EVALUATION_SEEDS.start}")
    return seeds


def dagger_seed(seed: int, round_: int, k: int) -> int:
    """The seed of learner episode ``k`` of DAgger round ``round_`` (1-based) of a run with ``seed``:
    ``DAGGER_SEED_BASE + 100000 seed + 1000 round + k`` (k < 1000), disjoint across runs, rounds
    and from the evaluation seeds."""
    if not 0 <= k < 1000:
        raise ValueError(f"at most 1000 learner episodes per DAgger round, got episode index {k}")
    return DAGGER_SEED_BASE + 100_000 * int(seed) + 1000 * int(round_) + int(k)
