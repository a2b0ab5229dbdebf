"""``--ppo-baseline-commit`` of ``benchmarks/env_throughput.py``: another checkout's ``deform train
ppo`` (its ``PettingZooVecEnv``), checked out as a git worktree and timed in a child process
that imports that checkout's packages only, driven round by round."""

from __future__ import annotations

import json
import os
import sys

__all__ = ["FILING_COMMIT", "baseline_packages", "remove_baseline", "start_child", "end_child", "BaselinePPO"]

_PPO_WORKER = r"""
import json, sys, time
import torch
from stable_baselines3.common.callbacks import BaseCallback
from deform_train.ppo import PPOSettings, build_ppo
from deform_train.vec_env import PettingZooVecEnv
cfg = json.loads(sys.argv[1])
if cfg.get("torch_threads", 1):  # 0: torch's own default, as deform train ppo leaves it
    torch.set_num_threads(cfg.get("torch_threads", 1))
class Clock(BaseCallback):
    def __init__(self):
        super().__init__(); self.collect = 0.0
    def _on_rollout_start(self): self._t0 = time.perf_counter()
    def _on_rollout_end(self): self.collect += time.perf_counter() - self._t0
    def _on_step(self): return True
st = cfg["settings"]
settings = PPOSettings(n_steps=st["n_steps"], batch_size=st["batch_size"], n_epochs=st["n_epochs"], net_arch=tuple(st["net_arch"]))
model = build_ppo(PettingZooVecEnv(cfg["env"], copies=cfg["copies"], seed=0), settings, seed=0)
model.learn(model.n_steps * model.n_envs)
import deform_env, deform_policies, deform_train
print("ready " + json.dumps({m.__name__: m.__file__ for m in (deform_env, deform_policies, deform_train)}), flush=True)
for line in sys.stdin:
    steps = int(line)
    clock = Clock(); t0 = time.perf_counter()
    model.learn(steps, callback=clock, reset_num_timesteps=False)
    print(json.dumps({"total_s": time.perf_counter() - t0, "collect_s": clock.collect}), flush=True)
"""


#: the last commit before the throughput work: ``deform train ppo`` as it was when the throughput
#: issue was filed (its ``PettingZooVecEnv``), the reference of ``--ppo-baseline-commit``
FILING_COMMIT = "764964b"


def baseline_packages(commit: str, option: str = "--ppo-baseline-commit") -> tuple[str, str, str]:
    """A directory holding ``commit``'s ``deform_*`` packages (a detached git worktree of this
    repository in a temporary directory, with links named as its ``pyproject.toml`` installs
    the folders), for ``--ppo-baseline``.

    Returns:
        ``(packages directory, the commit's full hash, the worktree to remove afterwards)``.
    """
    import subprocess
    import tempfile
    import tomllib

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        sha = subprocess.run(["git", "-C", root, "rev-parse", "--verify", f"{commit}^{{commit}}"], check=True, capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError) as e:
        raise SystemExit(f"{option}: {commit!r} is not a commit of this repository ({root}): {e}") from None
    tmp = tempfile.mkdtemp(prefix=f"deform_baseline_{sha[:7]}_")
    tree = os.path.join(tmp, "tree")
    try:
        subprocess.run(["git", "-C", root, "worktree", "add", "--detach", "-f", tree, sha], check=True, capture_output=True, text=True)
        meta = tomllib.loads(subprocess.run(["git", "-C", root, "show", f"{sha}:pyproject.toml"], check=True, capture_output=True, text=True).stdout)
    except subprocess.CalledProcessError as e:
        remove_baseline(tree)
        raise SystemExit(f"{option} {commit}: {' '.join(e.cmd)} failed: {e.stderr.strip()}") from None
    tools = meta.get("tool", {}).get("setuptools", {})
    dirs = {name: name for name in tools.get("packages", []) if "." not in name} | tools.get("package-dir", {})
    dirs.setdefault("deform_env", "deform_env")
    pkgs = os.path.join(tmp, "pkgs")
    os.makedirs(pkgs)
    for name, folder in dirs.items():
        if name and os.path.isdir(os.path.join(tree, folder)):
            os.symlink(os.path.join(tree, folder), os.path.join(pkgs, name))
    return pkgs, sha, tree


def remove_baseline(tree: str) -> None:
    """Remove the worktree :func:`baseline_packages` made and its temporary directory."""
    import shutil
    import subprocess

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    subprocess.run(["git", "-C", root, "worktree", "remove", "--force", tree], check=False, capture_output=True)
    subprocess.run(["git", "-C", root, "worktree", "prune"], check=False, capture_output=True)
    shutil.rmtree(os.path.dirname(tree), ignore_errors=True)


def start_child(script: str, cfg: dict, pkgs: str, what: str):
    """``python -c script json(cfg)`` importing the packages of ``pkgs`` only; the child prints
    ``ready {module: file}`` first.  Returns ``(process, modules)``; RuntimeError (the child
    ended) if it did not start or imported a package from elsewhere."""
    import subprocess

    env = dict(os.environ, PYTHONPATH=pkgs)
    # -P and a working directory outside this checkout: the child imports the packages of
    # ``pkgs`` only (with ``python -c`` the current directory would come first on sys.path)
    proc = subprocess.Popen([sys.executable, "-P", "-c", script, json.dumps(cfg)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            env=env, cwd=pkgs)
    line = proc.stdout.readline()
    modules = json.loads(line[len("ready "):]) if line.startswith("ready ") else None
    outside = {k: v for k, v in (modules or {}).items() if not os.path.abspath(v).startswith(os.path.abspath(pkgs) + os.sep)}
    if modules is None or outside:
        end_child(proc)
        raise RuntimeError(f"the {what} ({pkgs}) " + (f"imported packages from outside it: {outside}" if modules else f"did not start: {line!r}"))
    return proc, modules


def end_child(proc) -> None:
    """Close a :func:`start_child` process's input and wait for it (killed after 30 s)."""
    import subprocess

    try:
        proc.stdin.close()
        proc.wait(timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        proc.kill()
        proc.wait()


class BaselinePPO:
    """Today's ``deform train ppo`` (``PettingZooVecEnv``) from another checkout's packages, in a
    child process driven round by round."""

    def __init__(self, pkgs: str, copies: int, settings, env: dict, torch_threads: int = 1) -> None:
        cfg = {"copies": copies, "env": env, "torch_threads": torch_threads,
               "settings": {k: getattr(settings, k) for k in ("n_steps", "batch_size", "n_epochs")} | {"net_arch": list(settings.net_arch)}}
        #: where the child's deform_env, deform_policies and deform_train came from
        self.proc, self.modules = start_child(_PPO_WORKER, cfg, pkgs, "baseline PPO worker")

    def learn(self, steps: int) -> tuple[float, float]:
        self.proc.stdin.write(f"{steps}\n")
        self.proc.stdin.flush()
        r = json.loads(self.proc.stdout.readline())
        return r["collect_s"], r["total_s"]

    def close(self) -> None:
        end_child(self.proc)
