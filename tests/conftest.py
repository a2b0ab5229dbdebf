import json
import os
from pathlib import Path

import pytest

# one thread per numerical library: pytest -n 2 runs two test processes on 2 cores (see deform_env.parallel)
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

# POT loads torch for its torch backend (about 2.4 s in every process that imports the expert);
# the tests hand POT numpy arrays only, and the learned policies import torch themselves
os.environ.setdefault("POT_BACKEND_DISABLE_PYTORCH", "1")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("XDG_RUNTIME_DIR", "/tmp")


#: seconds each test took in one run of the whole suite (tests of a second or more; AMD EPYC, 2 workers)
_DURATIONS = json.loads((Path(__file__).parent / "data" / "test_durations.json").read_text())


def pytest_collection_modifyitems(config, items):
    """The longest tests first (by ``data/test_durations.json``; the slow ones before the rest
    among those it does not list, the order otherwise kept): two workers that steal each other's
    work then end together, instead of one waiting while the other runs a long expert episode
    it took last.  Refresh the file after adding long tests (its numbers only order the run)."""
    # the tests of a module with an expensive module-scoped fixture run back to back, as one block
    # placed by its total time, so that a worker sets the fixture up once (a local Ray cluster:
    # about 5 s each time)
    def block(item) -> str | None:
        mod = item.nodeid.split("::")[0]
        return mod if mod in _TOGETHER else None

    totals: dict[str, float] = {}
    for item in items:
        if block(item):
            totals[block(item)] = totals.get(block(item), 0.0) + _DURATIONS.get(item.nodeid, 0.0)
    items.sort(key=lambda item: (-(totals[block(item)] if block(item) else _DURATIONS.get(item.nodeid, 0.0)), item.get_closest_marker("slow") is None,
                                 block(item) or ""))


#: modules whose tests share an expensive module-scoped fixture (see pytest_collection_modifyitems)
_TOGETHER = {"tests/test_ray_backend.py"}


#: where pytest_configure keeps (the variable's value before, the directory it made)
_SHARED = pytest.StashKey[tuple]()


def pytest_configure(config):
    """The kernel cache refreshed if stale, and the session's directory of shared episodes
    (``shared_episodes.py``), both by the process that starts the session: the directory is
    made afresh in the system's temporary directory and removed at its end (whatever the
    variable held before is put back); pytest-xdist workers inherit its environment variable."""
    import tempfile

    from shared_episodes import ENV_VAR

    if hasattr(config, "workerinput"):
        return
    # numba's cache checks a kernel's own file only: drop it when any compiled module changed,
    # so that no test runs a kernel built from older sources (deform_lab.numba_cache)
    from deform_lab.numba_cache import refresh

    refresh()
    config.stash[_SHARED] = (os.environ.get(ENV_VAR), tempfile.mkdtemp(prefix="deform-shared-episodes-"))
    os.environ[ENV_VAR] = config.stash[_SHARED][1]


def pytest_unconfigure(config):
    import shutil

    from shared_episodes import ENV_VAR

    made = config.stash.get(_SHARED, None)
    if made:
        before, path = made
        shutil.rmtree(path, ignore_errors=True)
        if before is None:
            os.environ.pop(ENV_VAR, None)
        else:
            os.environ[ENV_VAR] = before
