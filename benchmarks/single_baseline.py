"""``--single-baseline-commit`` of ``benchmarks/env_throughput.py``: a checkout's single env (its
``deform_env.parallel_env``), timed in a child process that imports that checkout's packages
only, driven chunk by chunk.

The benchmark runs two, that commit's and this checkout's, a chunk of one beside each of the
other's with the same pooled random actions: the ratio of each pair measures the change of the
code whatever the machine's speed that day.  Both sides in children: one timed against the
parent process itself came out 1.5 to 1.8 times slower than against a child of the same code."""

from __future__ import annotations

import json
import os

from ppo_baseline import end_child, start_child

__all__ = ["BaselineSingle"]

_SINGLE_WORKER = r"""
import json, sys
import deform_env
cfg = json.loads(sys.argv[1])
sys.path.insert(0, cfg["bench_dir"])  # the timing loop (it imports nothing of the project)
from pz_runner import pz_runner
run = pz_runner(deform_env.parallel_env(scenario=cfg["scenario"], num_robots=cfg["num_robots"], **cfg["kwargs"]), cfg["seed"])
print("ready " + json.dumps({"deform_env": deform_env.__file__}), flush=True)
for line in sys.stdin:
    print(json.dumps(run(int(line))), flush=True)
"""


class BaselineSingle:
    """A checkout's ``parallel_env(scenario, num_robots, **kwargs)`` in a child process,
    stepped as the benchmark's own single-env runner steps ours (seeded pooled actions).

    Args:
        pkgs: a directory holding that checkout's ``deform_*`` packages
            (:func:`ppo_baseline.baseline_packages`).
        scenario, num_robots, kwargs: the env's arguments.
        seed: the reset's and the action spaces' seed.
    """

    def __init__(self, pkgs: str, scenario: str, num_robots: int, kwargs: dict | None = None, seed: int = 0) -> None:
        cfg = {"scenario": scenario, "num_robots": num_robots, "kwargs": kwargs or {}, "seed": seed, "bench_dir": os.path.dirname(os.path.abspath(__file__))}
        #: where the child's deform_env came from
        self.proc, self.modules = start_child(_SINGLE_WORKER, cfg, pkgs, "baseline env worker")

    def __call__(self, steps: int) -> float:
        """Seconds the child took for ``steps`` steps (resetting a finished episode)."""
        self.proc.stdin.write(f"{steps}\n")
        self.proc.stdin.flush()
        return float(json.loads(self.proc.stdout.readline()))

    def close(self) -> None:
        """End the child (killed if it has not ended 30 s after its input closed)."""
        end_child(self.proc)
