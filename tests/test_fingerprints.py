"""Every shipped policy still acts as recorded: the corridor cases of the stored fingerprints.

The whole set (every built-in scenario, 190 cases) is checked by
``python tests/action_fingerprints.py --check tests/data/action_fingerprints.json``; a change
meant to alter behaviour rewrites the file with ``--write`` and says so in its commit.  The file
holds a set per set of numerics (OpenBLAS kernel / NumPy SIMD, see ``action_fingerprints``); the
tests compare with the set of the numerics they run, and are skipped, saying so, where there is none
(or where that set has no entry for a case: a newly shipped model is recorded only for the numerics
of the machine it was recorded on).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from action_fingerprints import POLICIES, STEPS, case_name, digest, fingerprint, kernel, stored
from shared_episodes import corridor_episode

STORED = stored(str(Path(__file__).parent / "data" / "action_fingerprints.json"))
needs_set = pytest.mark.skipif(not STORED, reason=f"no action fingerprints recorded for numerics {kernel()} (tests/action_fingerprints.py --write)")


@pytest.mark.slow
@needs_set
@pytest.mark.parametrize("policy", POLICIES)
def test_actions_on_the_corridor_are_as_recorded(policy):
    if f"{policy}|corridor" not in STORED:
        pytest.skip(f"{policy}|corridor has no fingerprint recorded for numerics {kernel()}")
    shared = corridor_episode(policy, STEPS)  # the episode other tests read too (shared_episodes.py)
    if shared is not None:
        name, got = case_name((policy, "corridor", None)), digest(shared.actions)
    else:
        name, got = fingerprint((policy, "corridor", None))
    assert got == STORED[name], f"{name}: the actions changed (re-record with --write if that is intended)"


@pytest.mark.slow
@needs_set
def test_the_table2_mode_of_the_expert_is_as_recorded():
    case = ("deform", "open", "triangle")
    if case_name(case) not in STORED:  # e.g. the fatrop-based expert, recorded for Haswell/AVX2 only
        pytest.skip(f"{case_name(case)} has no fingerprint recorded for numerics {kernel()}")
    name, digest = fingerprint(case)
    assert digest == STORED[name]
