import json
import os
from pathlib import Path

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
    items.sort(key=lambda item: (-_DURATIONS.get(item.nodeid, 0.0), item.get_closest_marker("slow") is None))
