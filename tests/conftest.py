import os

# one thread per numerical library: pytest -n 2 runs two test processes on 2 cores (see deform_env.parallel)
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("XDG_RUNTIME_DIR", "/tmp")


def pytest_collection_modifyitems(config, items):
    """The slow tests first (the order is otherwise kept): with two workers stealing each other's
    work, a long expert episode started last would leave one worker waiting for the other."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
