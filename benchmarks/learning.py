"""Learned policies against the DEFORM expert: trains BC, DAgger, PPO and BC+PPO and writes
``docs/results/learning.md`` with a learning-curve figure.

    python benchmarks/learning.py [--stage all|train|eval|report] [--models models] [--out docs/results]
        [--ppo-timesteps 1e6] [--bcppo-timesteps 5e5] [--episodes 10]

Stages (each reads what the previous wrote, so they can be re-run one at a time):

* ``train``: BC on 12 expert episodes (``corridor`` on the even seeds 0-10, ``random_corridor``
  on the odd seeds 1-11); DAgger (3 rounds x 4 learner episodes) from the BC model; PPO from
  scratch on ``random_corridor``; PPO from the BC weights (BC+PPO), with the team-shared reward
  and, separately for twice the steps, with per-robot rewards and a collision weight of 5.  Every command, seed and wall time is
  recorded in ``models/*.json``.
* ``eval``: every learned model and the expert on ``corridor`` (seeds 0-9), ``random_corridor``
  on held-out seeds 100-109 (training used seeds below 100) and ``obstacle_rich`` (seeds 0-9),
  through :func:`deform_lab.evaluation.evaluate`; rows in ``docs/results/learning_rows.json``,
  rewritten after each method and scenario.  A rerun evaluates only what is missing: a row is
  kept when the running code version made it and, for a model, from the same model file (its
  sha256 in the row), so a retrained model is evaluated again.

``train`` skips a model whose ``.zip`` exists, so the whole script resumes model by model (a
model interrupted while training starts again).
* ``report``: the Markdown table and ``learning_curve.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

SCENARIOS = {"corridor": range(0, 10), "random_corridor": range(100, 110), "obstacle_rich": range(0, 10)}
MODELS = ("bc_corridor", "dagger_corridor", "ppo_corridor", "bcppo_corridor", "bcppo_safe_corridor")


def train(models: Path, ppo_timesteps: int, bcppo_timesteps: int) -> None:
    from deform_train.imitation import train_bc, train_dagger
    from deform_train.ppo import train_ppo

    models.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    if not (models / "bc_corridor.zip").exists():
        train_bc(["corridor", "random_corridor"], episodes=12, seed=0, out=models / "bc_corridor", epochs=30)
        print(f"bc done {time.perf_counter() - t:.0f} s", flush=True)
    if not (models / "dagger_corridor.zip").exists():
        train_dagger(["corridor", "random_corridor"], rounds=3, episodes_per_round=4, seed=0, out=models / "dagger_corridor",
                     init_from=str(models / "bc_corridor.zip"), bc_episodes=12, epochs=10)
        print(f"dagger done {time.perf_counter() - t:.0f} s", flush=True)
    if not (models / "ppo_corridor.zip").exists():
        train_ppo("random_corridor", ppo_timesteps, 0, models / "ppo_corridor", copies=4, progress_bar=False, checkpoint_every=0)
        print(f"ppo done {time.perf_counter() - t:.0f} s", flush=True)
    if not (models / "bcppo_corridor.zip").exists():
        train_ppo("random_corridor", bcppo_timesteps, 0, models / "bcppo_corridor", copies=4, progress_bar=False, checkpoint_every=0,
                  init_from=str(models / "bc_corridor.zip"))
        print(f"bc+ppo done {time.perf_counter() - t:.0f} s", flush=True)
    if not (models / "bcppo_safe_corridor.zip").exists():
        from deform_env.rewards import RewardConfig

        train_ppo("random_corridor", 2 * bcppo_timesteps, 0, models / "bcppo_safe_corridor", copies=4, progress_bar=False, checkpoint_every=0,
                  init_from=str(models / "bc_corridor.zip"), rewards=RewardConfig(per_robot=True, w_collision=5.0))
        print(f"bc+ppo (per-robot reward) done {time.perf_counter() - t:.0f} s", flush=True)


def _model_sha256(policy: str) -> str:
    """The sha256 of an ``sb3:PATH.zip`` policy's model file."""
    import hashlib

    return hashlib.sha256(Path(policy.split(":", 1)[1]).read_bytes()).hexdigest()


def evaluate_all(models: Path, out: Path, episodes: int, reuse_expert: Path | None) -> None:
    """Evaluate every model of ``models`` and the expert; resumable.

    ``OUT/learning_rows.json`` is rewritten after every (method, scenario), and a rerun keeps a
    row only when the running code version and row schema made it and, for a model, from the
    model file it was evaluated on (``model_sha256``): a retrained model is evaluated again.
    An older row stays in the file until its episode has run again; rows of a model whose file
    is absent are kept as they are (they cannot be checked).
    """
    from deform_env.provenance import ROW_SCHEMA, code_version
    from deform_lab.evaluation import evaluate

    rows_path = out / "learning_rows.json"
    old = json.loads(rows_path.read_text()) if rows_path.exists() else []
    pols = [f"sb3:{models / m}.zip" for m in MODELS if (models / f"{m}.zip").exists()]
    sha = {p: _model_sha256(p) for p in pols}

    def current(r: dict) -> bool:
        made_here = r.get("code_version") == code_version() and r.get("row_schema") == ROW_SCHEMA
        return made_here and (r["policy"] == "deform" or (r["policy"] in sha and r.get("model_sha256") == sha[r["policy"]]))

    absent = [r for r in old if r["policy"] != "deform" and r["policy"] not in sha]  # models evaluated before and not here now
    have = {(r["policy"], r["scenario"], r["seed"]): r for r in old if current(r)}
    if reuse_expert and reuse_expert.exists():  # expert rows already measured (Table III's), of this code version only
        for r in json.loads(reuse_expert.read_text()):
            if r["policy"] == "deform" and r["scenario"] in SCENARIOS and current(r):
                have.setdefault(("deform", r["scenario"], r["seed"]), r)
    earlier = {(r["policy"], r["scenario"], r["seed"]): r for r in old if r["policy"] == "deform" or r["policy"] in sha}  # kept until replaced
    plan = [(p, sc, k) for sc, seeds in SCENARIOS.items() for p in [*pols, "deform"] for k in list(seeds)[:episodes]]
    out.mkdir(parents=True, exist_ok=True)

    def save() -> None:
        rows = [*absent, *(have.get(k) or earlier[k] for k in plan if k in have or k in earlier)]
        tmp = rows_path.with_name(rows_path.name + ".tmp")
        tmp.write_text(json.dumps(rows, indent=1, default=str))
        tmp.replace(rows_path)

    for sc, seeds in SCENARIOS.items():
        seeds = list(seeds)[:episodes]
        for pol in [*pols, "deform"]:
            missing = [k for k in seeds if (pol, sc, k) not in have]
            if not missing:
                continue
            for r in evaluate([pol], [sc], missing, progress=False):
                r.pop("demo", None)
                if pol != "deform":
                    r["model_sha256"] = sha[pol]
                have[(pol, sc, r["seed"])] = r
            save()
        print(f"eval {sc} done", flush=True)
    save()


def _name(policy: str) -> str:
    if policy == "deform":
        return "DEFORM expert"
    stem = Path(policy.split(":", 1)[1]).stem
    return {"bc_corridor": "BC", "dagger_corridor": "DAgger", "ppo_corridor": "PPO", "bcppo_corridor": "BC+PPO",
            "bcppo_safe_corridor": "BC+PPO, per-robot reward"}.get(stem, stem)


def report(models: Path, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from deform_lab.evaluation import aggregate

    rows = json.loads((out / "learning_rows.json").read_text())
    agg = aggregate(rows)
    order = ["DEFORM expert", "BC", "DAgger", "PPO", "BC+PPO", "BC+PPO, per-robot reward"]
    lines = ["| scenario | method | n | SR % [95 % CI] | time (s) | collisions | e_dist (m) | e_sim |", "|---|---|---|---|---|---|---|---|"]
    for sc in SCENARIOS:
        for a in sorted((x for x in agg if x["scenario"] == sc), key=lambda x: order.index(_name(x["policy"])) if _name(x["policy"]) in order else 99):
            def ms(k, a=a):
                mu, sd = a[f"{k}_mean"], a[f"{k}_std"]
                return "–" if not np.isfinite(mu) else f"{mu:.3g} ± {sd:.2g}"

            lines.append(f"| {sc} | {_name(a['policy'])} | {a['episodes']} | {100 * a['success_rate']:.0f} [{100 * a['sr_ci_low']:.0f}, {100 * a['sr_ci_high']:.0f}] | "
                         f"{ms('time')} | {ms('collisions')} | {ms('e_dist_own')} | {ms('e_sim_nominal')} |")
    cost = ["| model | algorithm | training data | robot-steps | wall time (s) | command |", "|---|---|---|---|---|---|"]
    for m in MODELS:
        side = models / f"{m}.json"
        if not side.exists():
            continue
        info = json.loads(side.read_text())
        steps = info.get("timesteps") or info.get("samples")
        data = (f"{info.get('expert_episodes', info.get('bc_episodes'))} expert episodes" if info["algo"] in ("BC", "DAgger") else f"RL on {info.get('scenario')}")
        if info["algo"] == "DAgger":
            data += f" + {sum(1 for _ in info.get('rounds', []))} rounds x learner episodes"
        cost.append(f"| {m} | {info['algo']} | {data} | {steps} | {info.get('wall_s')} | `{info.get('command', '')}` |")
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
    for m, label in (("ppo_corridor", "PPO"), ("bcppo_corridor", "BC+PPO"), ("bcppo_safe_corridor", "BC+PPO, per-robot reward")):
        path = models / f"{m}_curve.csv"
        if not path.exists():
            continue
        data = np.genfromtxt(path, delimiter=",", names=True)
        # episode-weighted means over 100 000-step bins (few episodes end in one rollout)
        bins = (data["timesteps"] // 100_000).astype(int)
        xs, ret, suc = [], [], []
        for b in np.unique(bins):
            m = (bins == b) & (data["episodes"] > 0)
            if not m.any():
                continue
            w = data["episodes"][m]
            xs.append((b + 0.5) * 100_000)
            ret.append(float(np.sum(w * data["return_mean"][m]) / w.sum()))
            suc.append(float(np.sum(w * data["success_rate"][m]) / w.sum()))
        ax[0].plot(xs, ret, marker="o", ms=3, label=label)
        ax[1].plot(xs, suc, marker="o", ms=3, label=label)
    ax[0].set_xlabel("robot-steps")
    ax[0].set_ylabel("mean episode return")
    ax[1].set_xlabel("robot-steps")
    ax[1].set_ylabel("success rate (training episodes)")
    for a in ax:
        a.legend(fontsize=8)
    fig.suptitle("PPO learning curves on random_corridor (episode-weighted means per 100k robot-steps)", fontsize=9)
    fig.savefig(out / "learning_curve.png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    meta = f"{len(rows)} episodes; {os.cpu_count()} cores ({platform.machine()})"
    (out / "learning_measured.md").write_text("\n".join(lines) + "\n\n" + meta + "\n\n" + "\n".join(cost) + "\n")
    print("\n".join(lines))
    print("\n".join(cost))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--stage", default="all", choices=["all", "train", "eval", "report"])
    p.add_argument("--models", default="models")
    p.add_argument("--out", default="docs/results")
    p.add_argument("--ppo-timesteps", default="1e6")
    p.add_argument("--bcppo-timesteps", default="5e5")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--reuse-expert", default="docs/results/table3_rows.json", help="expert rows already measured")
    a = p.parse_args()
    models, out = Path(a.models), Path(a.out)
    if a.stage in ("all", "train"):
        train(models, int(float(a.ppo_timesteps)), int(float(a.bcppo_timesteps)))
    if a.stage in ("all", "eval"):
        evaluate_all(models, out, a.episodes, Path(a.reuse_expert) if a.reuse_expert else None)
    if a.stage in ("all", "report"):
        report(models, out)


if __name__ == "__main__":
    main()
