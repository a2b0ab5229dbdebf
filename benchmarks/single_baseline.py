"""``--single-baseline-commit`` of ``benchmarks/env_throughput.py``: a checkout's single env (its
``deform_env.parallel_env``), timed in a child process that imports that checkout's packages
only, driven chunk by chunk.

The benchmark runs two, that commit's and this checkout's, a chunk of one right after each of
the other's with the same pooled random actions: the ratio of each pair measures the change of
the code whatever the machine's speed that day.  Both sides in children: one timed against the
parent process itself came out 1.5 times slower than against a child of the same code."""

from __future__ import annotations

import json
import os
import sys

__all__ = ["BaselineSingle"]

_SINGLE_WORKER = r"""
import json, sys, time
import deform_env
cfg = json.loads(sys.argv[1])
env = deform_env.parallel_env(scenario=cfg["scenario"], num_robots=cfg["num_robots"], **cfg["kwargs"])
env.reset(seed=cfg["seed"])
for a in env.possible_agents:
    env.action_space(a).seed(cfg["seed"])
pool = [{a: env.action_space(a).sample() for a in env.possible_agents} for _ in range(256)]
print("ready " + json.dumps({"deform_env": deform_env.__file__}), flush=True)
k = 0
for line in sys.stdin:
    steps = int(line)
    t0 = time.perf_counter()
    for _ in range(steps):
        if not env.agents:
            env.reset()
        acts = pool[k % 256]
        env.step({a: acts[a] for a in env.agents})
        k += 1
    print(json.dumps(time.perf_counter() - t0), flush=True)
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
        import subprocess

        cfg = {"scenario": scenario, "num_robots": num_robots, "kwargs": kwargs or {}, "seed": seed}
        envv = dict(os.environ, PYTHONPATH=pkgs)
        # -P and a working directory outside this checkout: the child imports ``pkgs`` only
        self.proc = subprocess.Popen([sys.executable, "-P", "-c", _SINGLE_WORKER, json.dumps(cfg)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     text=True, env=envv, cwd=pkgs)
        line = self.proc.stdout.readline()
        if not line.startswith("ready "):
            self.close()
            raise RuntimeError(f"the baseline env worker ({pkgs}) did not start: {line!r}")
        #: where the child's deform_env came from
        self.modules: dict[str, str] = json.loads(line[len("ready "):])
        outside = {k: v for k, v in self.modules.items() if not os.path.abspath(v).startswith(os.path.abspath(pkgs) + os.sep)}
        if outside:
            self.close()
            raise RuntimeError(f"the baseline env worker imported packages from outside {pkgs}: {outside}")

    def __call__(self, steps: int) -> float:
        """Seconds the child took for ``steps`` steps (resetting a finished episode)."""
        self.proc.stdin.write(f"{steps}\n")
        self.proc.stdin.flush()
        return float(json.loads(self.proc.stdout.readline()))

    def close(self) -> None:
        """End the child (killed if it has not ended 30 s after its input closed)."""
        import subprocess

        try:
            self.proc.stdin.close()
            self.proc.wait(timeout=30)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait()
