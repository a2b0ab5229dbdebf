"""The env's whole output on recorded episodes is bit for bit what it was (``tests/env_episodes.py``).

The digests in ``tests/data/env_episodes.json`` were written before the env's step was fused
into compiled kernels (issue 15); every later change must keep them.  The file's cases are of
AVX-512 machines (the same with OpenBLAS's SkylakeX and Haswell kernels); where NumPy's AVX2
loops round a metric differently, the cases recorded for those numerics are compared instead
(``env_episodes.expected``).
"""

import json
from pathlib import Path

import pytest
from env_episodes import CASES, expected, run_case

_WANT = expected(json.loads((Path(__file__).parent / "data" / "env_episodes.json").read_text()))


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_recorded_episode_is_unchanged(case):
    got = run_case(case)
    want = _WANT[case[0]]
    assert got["episode"] == want["episode"]
    assert got == want
