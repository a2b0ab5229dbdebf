"""Simulation throughput beside its peers, in one run: the single env against PettingZoo MPE2's
``simple_spread``, the vector env against VMAS ``navigation``, and PPO on both vector adapters.

Sections (``--sections single,vector,ppo``, all by default):

* **single**: env-steps/s of ``deform_env.parallel_env`` (both sensors: 72 lidar + 64 depth
  rays per robot; the episode metrics on, as always) at N = 4 and 12 (``corridor``) and 50
  (``open``), and of MPE2 ``simple_spread`` at the same N and at its default N = 3.  MPE2
  renamed the env in 1.2 (``simple_spread_v4``; ``simple_spread_v3`` before): the newest the
  installed MPE2 has is used, and its name is printed.  Random actions from a pool of 256 joint
  actions drawn before timing; episodes reset as they end (reset cost included at each env's
  natural episode length).  At N = 50 the same env is also timed with ``threads=2`` (the ray
  cast and the closest library shape side by side), with ``dynamics="kinematic"`` and with both,
  with ``lazy_infos=True``, with ``ray_directions="rotated"`` (each ray's direction without
  trigonometry) and with the kinematic dynamics, lazy infos and rotated rays together.
  ``--single-baseline-commit SHA`` also times that commit's env and this checkout's at each N on
  the defaults, each in a child process, a chunk of theirs right after each of ours
  (``ratios_vs_baseline``: the median over the chunk pairs of their time over ours, a code
  change's effect whatever the machine's speed that day).  ``--single-profile`` then runs our
  env at the largest N under cProfile (``profile``: the functions with the most time of their
  own, per step; :mod:`profiles`).
* **vector**: env-steps/s (and robot-steps/s) of ``deform_env.vector.VectorFormationEnv``
  (``corridor``, N = 4, both sensors; metrics off and on) against VMAS ``navigation`` (4 agents
  with 12-ray lidar, CPU, continuous actions) at B = 1, 64, 1024 and 4096 worlds, in two groups:
  torch on one thread beside ours on one, and torch on its default (2 here) beside ours on as
  many (the vector env's ``threads``).  Ours is also measured with VMAS's sensing
  (``deform_lidar12_metrics_off``: a 12-ray lidar, no camera), to show what the rays cost, and
  on ``dynamics="kinematic"`` (``deform_kinematic_*``: the robot model in one compiled call
  instead of pymunk), and with ``ray_directions="rotated"`` on either dynamics
  (``deform_rotated_*``, ``deform_kinematic_rotated_*``).  ``trig_floor``: what the exact ``cos`` and ``sin`` of one world's ray
  directions alone cost, the bound they put on a thread's env-steps/s.  The work per world differs: ours casts 136 rays per robot and steps a pymunk
  space with 5 sub-steps; VMAS casts 12 and integrates its own simple physics in torch.  VMAS runs on torch,
  whose default thread count and single thread give very different figures on a busy machine:
  both are measured.
* **ppo**: SB3 PPO with the same network and hyper-parameters (``PPOSettings``) on today's
  ``PettingZooVecEnv`` (env copies stepped one after another) and on ``VectorVecEnv``
  (``--ppo-copies`` worlds stepped together, on ``--ppo-threads`` threads, 2 as in ``deform
  train ppo``; and the same on ``dynamics="kinematic"``): robot-steps/s of rollout collection alone and of
  end-to-end training (collection plus the update), and the update's share.  torch runs on one
  thread for every engine unless ``--ppo-torch-threads`` says otherwise (0: as ``deform train
  ppo`` runs: torch's own default, 2 here, for the copies, the baseline and the vector engines'
  updates, and one thread for the vector engines' rollouts).  ``--ppo-baseline
  DIR`` also times ``PettingZooVecEnv`` of another checkout (e.g. the commit before the speed
  work) in a child process, interleaved round by round.

This script is the command line; each section lives in a module of its own (``single_section``,
``vector_section``, ``ppo_section``), all timed by the one loop of ``interleave``.

Every figure interleaves the measured things in rounds so machine noise hits them alike; each
round's time is split into chunks, the runners taking turns chunk by chunk, and the median and
95th percentile over the chunks are printed (steps/s at the median, step time at p95).  Each
N = 50 variant of the single env is also timed against the defaults' chunk of the same turn
(``time_ratio_vs``: the median of its time per step over theirs).  Quote ratios measured in
the same run.

Usage::

    python benchmarks/env_throughput.py [--steps 3000] [--rounds 3] [--sections single,vector,ppo] [--json] [--tiny] [--load K] [--out FILE]

``--load K`` runs K busy processes (one core each) beside the measurement, to read the same
figures under load.  ``--tiny`` shrinks every section (B up to 8, a few hundred steps) for a smoke test.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # the benchmarks' own modules, however this file is loaded
from busy import busy  # noqa: E402
from ppo_baseline import FILING_COMMIT, baseline_packages, remove_baseline  # noqa: E402
from ppo_section import ppo_section  # noqa: E402
from single_section import single_section  # noqa: E402
from vector_section import vector_section  # noqa: E402


# ---------------------------------------------------------------------------------- main
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000, help="single env: steps per round at N <= 4 (fewer for larger N)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--sections", default="single,vector,ppo")
    ap.add_argument("--ppo-copies", type=int, default=32, help="ppo: env copies / worlds (x 4 robots = slots)")
    ap.add_argument("--vmas-threads", type=int, default=None, help="vector: torch threads of VMAS's second group (default: torch's own default); one thread is always measured")
    ap.add_argument("--ppo-baseline", default=None, metavar="PKGS",
                    help="ppo: also time PettingZooVecEnv of another checkout (a directory holding its deform_* packages) in a child process, interleaved")
    ap.add_argument("--ppo-threads", type=int, default=2, help="ppo: threads of the vector engine's compiled step (deform train ppo's default)")
    ap.add_argument("--single-baseline-commit", default=None, metavar="SHA",
                    help="single: also time this commit's env at each N on the defaults (a git worktree, in a child process), in the same rounds; "
                         "the JSON gets ours over it (ratios_vs_baseline)")
    ap.add_argument("--ppo-baseline-commit", default=None, metavar="SHA",
                    help=f"ppo: --ppo-baseline with this commit's packages, checked out as a git worktree (e.g. {FILING_COMMIT}, the code when the throughput issue was filed)")
    ap.add_argument("--ppo-torch-threads", type=int, default=1,
                    help="ppo: torch's threads for every engine and the baseline (default 1); 0: as deform train ppo runs, torch's own default "
                         "everywhere except the vector engines' rollouts, on one thread")
    ap.add_argument("--single-profile", action="store_true", help="single: also cProfile our env's steps at the largest N (the functions with the most time)")
    ap.add_argument("--ppo-profile", action="store_true", help="ppo: also cProfile one update of the vector engine's model (the functions with the most time)")
    ap.add_argument("--ppo-epochs", type=int, default=None, help="ppo: n_epochs of the update (default: PPOSettings')")
    ap.add_argument("--ppo-batch", type=int, default=None, help="ppo: batch_size of the update (default: PPOSettings')")
    ap.add_argument("--tiny", action="store_true", help="every section at a tiny size (a smoke test)")
    ap.add_argument("--load", type=int, default=0, help="busy processes running beside the measurement (0: quiet); the JSON records it")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--out", default=None, help="also write the figures, stamped with the code version and the machine, to this JSON file")
    args = ap.parse_args()
    from deform_lab.numba_cache import refresh

    if refresh():  # never time kernels built from older sources (see deform_lab.numba_cache)
        print("kernel cache: stale, removed (the first calls compile)", file=sys.stderr, flush=True)
    sections = {s.strip() for s in args.sections.split(",") if s.strip()}
    unknown = sections - {"single", "vector", "ppo"}
    if unknown:
        ap.error(f"unknown sections {sorted(unknown)}; choose from single, vector, ppo")
    if args.ppo_baseline and args.ppo_baseline_commit:
        ap.error("give --ppo-baseline or --ppo-baseline-commit, not both")
    if args.ppo_threads < 1:
        ap.error(f"--ppo-threads must be at least 1, got {args.ppo_threads}")
    if args.ppo_torch_threads < 0:
        ap.error(f"--ppo-torch-threads must be 0 (torch's default) or more, got {args.ppo_torch_threads}")
    ppo_only = [f for f, v in (("--ppo-baseline", args.ppo_baseline), ("--ppo-baseline-commit", args.ppo_baseline_commit), ("--ppo-profile", args.ppo_profile))
                if v]
    if ppo_only and "ppo" not in sections:
        ap.error(f"{', '.join(ppo_only)} need{'s' if len(ppo_only) == 1 else ''} the ppo section (--sections ...,ppo)")
    single_only = [f for f, v in (("--single-baseline-commit", args.single_baseline_commit), ("--single-profile", args.single_profile)) if v]
    if single_only and "single" not in sections:
        ap.error(f"{', '.join(single_only)} need{'s' if len(single_only) == 1 else ''} the single section (--sections single,...)")
    if args.load < 0:
        ap.error(f"--load must be >= 0, got {args.load}")
    steps = min(args.steps, 200) if args.tiny else args.steps
    out: dict = {"load_average": os.getloadavg(), "cpus": os.cpu_count(), "load": args.load}
    if "ppo" in sections:  # torch's own default, read before the vector section sets it
        import torch

        args.torch_default_threads = torch.get_num_threads()
    with busy(args.load):
        _measure(args, sections, steps, out)
    out["load_average_end"] = os.getloadavg()
    if args.out:
        from deform_env.provenance import provenance

        doc = {"provenance": provenance(1), "argv": sys.argv[1:], **out}
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        tmp = args.out + ".tmp"
        with open(tmp, "w") as f:
            json.dump(doc, f, indent=1)
        os.replace(tmp, args.out)
    if args.json:
        print(json.dumps(out))
        return
    _print(out)


def _measure(args, sections: set, steps: int, out: dict) -> None:
    """The sections asked for, into ``out``."""
    if "single" in sections:
        tree = None
        if args.single_baseline_commit:
            pkgs, sha, tree = baseline_packages(args.single_baseline_commit, "--single-baseline-commit")
        try:
            s = single_section(steps, args.rounds, args.tiny, pkgs if tree else None, args.single_profile)
        finally:
            if tree:
                remove_baseline(tree)
        if tree:
            s["baseline_commit"] = sha
        out["single"] = s
        out["peer"] = s["peer"]  # the keys of earlier versions
        out["ratio_N4_vs_mpe2"] = s["ratios"]["N4"]
    if "vector" in sections:
        import torch

        out["vector"] = vector_section(args.rounds, args.tiny, args.vmas_threads or torch.get_num_threads())
    if "ppo" in sections:
        import numba

        tree = None
        if args.ppo_baseline_commit:
            args.ppo_baseline, sha, tree = baseline_packages(args.ppo_baseline_commit)
        try:
            out["ppo"] = ppo_section(4 if args.tiny else args.ppo_copies, 1 if args.tiny else args.rounds, args.tiny, args.ppo_baseline, args.ppo_epochs,
                                     args.ppo_batch, min(args.ppo_threads, numba.config.NUMBA_NUM_THREADS), args.ppo_profile,
                                     args.ppo_torch_threads or args.torch_default_threads, args.ppo_torch_threads == 0)
        finally:
            if tree:
                remove_baseline(tree)
        if args.ppo_baseline_commit:
            out["ppo"]["baseline_commit"] = sha


def _print(out: dict) -> None:
    if out.get("load"):
        print(f"load: {out['load']} busy process(es) beside the measurement")
    print(f"load average at start {tuple(round(x, 2) for x in out['load_average'])}, end {tuple(round(x, 2) for x in out['load_average_end'])} on {out['cpus']} cpus")
    if "single" in out:
        s = out["single"]
        print(f"\nsingle env ({s['peer']} peer)\n{'env':<30}{'steps/s median':>16}{'p95 step us':>13}{'robot-steps/s':>15}")
        for k, v in s["results"].items():
            print(f"{k:<30}{v['median']:>16,.0f}{v['p95_us']:>13,.0f}{v['robot_steps_per_s']:>15,.0f}")
        print("ratios deform / MPE2 at the same N: " + ", ".join(f"{k} {v:.2f}" for k, v in s["ratios"].items()))
        turns = [f"{k.removeprefix('deform_open_')} / {ref.removeprefix('deform_open_')} {r:.3f}" for k, v in s["results"].items()
                 for ref, r in v.get("time_ratio_vs", {}).items()]
        if turns:
            print("time per step over the same turn's: " + ", ".join(turns))
        if "ratios_vs_baseline" in s:
            print(f"ratios deform / {s.get('baseline_commit', s['baseline'])[:12]} at the same N, median of chunk pairs: "
                  + ", ".join(f"{k} {v:.3f}" for k, v in s["ratios_vs_baseline"].items())
                  + "; of the medians: " + ", ".join(f"{k} {v:.3f}" for k, v in s["median_ratios_vs_baseline"].items()))
        if "profile" in s:
            u = s["profile"]
            print(f"{u['env']} under cProfile: {u['profiled_us_per_step']:,.0f} us per step over {u['steps']} steps; most time of their own (us per step):")
            for r in u["top_tottime"]:
                print(f"  {r['share']:>5.0%} {r['us_per_step']:>7.1f}  {r['calls'] / u['steps']:>5.1f}/step  {r['function']}")
    if "vector" in out:
        v = out["vector"]
        print(f"\nvector env vs VMAS navigation (torch threads {v['torch_threads']}; ours on as many: {v.get('deform_threads')})")
        print(f"{'B':>6} {'group':<8}{'what':<38}{'env-steps/s':>14}{'robot-steps/s':>15}{'p95 us/world-step':>19}")
        for b, groups in v["results"].items():
            for g, res in groups.items():
                for k, x in res.items():
                    if not k.startswith("ratio"):
                        print(f"{b[1:]:>6} {g:<8}{k:<38}{x['env_steps_per_s']:>14,.0f}{x['robot_steps_per_s']:>15,.0f}{x['p95_us_per_world_step']:>19,.1f}")
                for k, ratio in res.items():
                    if k.startswith("ratio"):
                        what = "default" if k.startswith("ratio_vs_") else k.removeprefix("ratio_").split("_vs_")[0]
                        print(f"{'':>6} {g:<8}ratio deform ({what}, metrics off) / VMAS: {ratio:.2f}")
        if "trig_floor" in v:
            f = v["trig_floor"]
            print(f"exact cos + sin of one world's {f['rays_per_world']} ray angles: {f['us_per_world_step']:.1f} us "
                  f"(at most {f['env_steps_per_s_one_thread_at_most']:,.0f} env-steps/s per thread were that the whole step)")
    if "ppo" in out:
        p = out["ppo"]
        print(f"\nPPO, {p['copies']} copies x {p['robots']} robots, settings {p['settings']}, vector engine on {p.get('vector_threads', 1)} threads, torch on {p.get('torch_threads', 1)}")
        for k, x in p["results"].items():
            print(f"{k:<42} rollout {x['collect_robot_steps_per_s']:>9,.0f} robot-steps/s   end-to-end {x['train_robot_steps_per_s']:>9,.0f}   update share {x['update_share']:.0%}")
        print(f"ratios vector / copies: rollout {p['rollout_ratio']:.2f}, end-to-end {p['train_ratio']:.2f}")
        if "update_profile" in p:
            u = p["update_profile"]
            print(f"one update: {u['update_s']:.2f} s, {u['gradient_steps']} gradient steps on {u['samples']} samples; most time of their own:")
            for r in u["top_tottime"]:
                print(f"  {r['share']:>5.0%}  {r['calls']:>7}  {r['function']}")
        if "baseline" in p:
            print(f"ratios vector / copies of {p['baseline']}: rollout {p['rollout_ratio_vs_baseline']:.2f}, end-to-end {p['train_ratio_vs_baseline']:.2f}")
            print(f"ratios vector (kinematic dynamics) / copies of {p['baseline']}: rollout {p['kinematic_rollout_ratio_vs_baseline']:.2f}, "
                  f"end-to-end {p['kinematic_train_ratio_vs_baseline']:.2f}")


if __name__ == "__main__":
    sys.exit(main())
