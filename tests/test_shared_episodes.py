"""The session cache the tests share their costly episodes through (``shared_episodes.py``)."""

from __future__ import annotations

import os
from pathlib import Path

from shared_episodes import ENV_VAR, shared


def test_a_shared_value_is_made_once_per_session(tmp_path):
    root = os.environ.get(ENV_VAR)
    assert root and Path(root).is_dir(), "conftest.py sets the session's directory"
    calls = []

    def make():
        calls.append(1)
        return {"value": [1.5, "x"]}

    name = f"test-made-once-{os.getpid()}-{tmp_path.name}"
    assert shared(name, make) == {"value": [1.5, "x"]}
    assert shared(name, make) == {"value": [1.5, "x"]}  # read back, not made again
    assert len(calls) == 1 and (Path(root) / f"{name}.pkl").exists()
