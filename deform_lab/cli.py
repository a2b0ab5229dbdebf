"""The ``deform`` command.

``deform run --scenario S --policy P --seed K [--num-robots N] [--max-cycles M] [--json | --quiet] [--out DIR] [--video PATH] [--report PATH] [--camera follow|world] [--size 1280x720]``
    runs one episode, with a progress bar of simulated time (not with ``--json`` or
    ``--quiet``), and prints its metrics (``--json``: one JSON object on stdout).  With
    ``--out DIR`` it writes ``DIR/<scenario>.png`` (the trajectories with the team outline at
    intervals), ``DIR/<scenario>.mp4`` (the episode, real time: 10 frames/s, one per control
    step; ``.gif`` where imageio's ffmpeg plugin is missing) and ``DIR/<scenario>_report.png``
    (the multi-panel report); ``--video`` and ``--report`` name those files themselves.

``deform eval --policy P [--policy Q ...] --scenario S [...] --episodes 20 [--out DIR [--resume]] [--workers W] [--ray [ADDRESS]]``
    runs every (policy, scenario, seed) episode in worker processes, prints the table and, with
    ``--out``, appends each finished episode to ``rows.jsonl`` at once (provenance first) and
    writes ``rows.csv``, ``rows.json`` and ``table.md``.  Ctrl-C or a killed run leaves the
    finished rows; ``--resume`` runs only the missing episodes.  ``--ray`` runs each episode as a
    Ray task (:mod:`deform_lab.ray_backend`): alone it starts a local Ray, ``--ray auto`` joins
    this machine's cluster.

``deform bench table2|table3|figures [--out DIR [--resume [--allow-stale]]] [--repeats 5] [--episodes 20] [--ray [ADDRESS]]``
    reproduces the paper's Table II / III and Figs. 6, 8, 9b (:mod:`deform_lab.paper_tables`, :mod:`deform_lab.paper_figures`);
    ``--ray``: Table II's runs or Table III's episodes as Ray tasks.  With ``--out DIR`` every finished run is
    appended at once to ``DIR/table2_rows.jsonl`` (``table3_rows.jsonl``; a provenance line
    first per session) and after the sweep ``DIR/table2_rows.json`` (the rows the documents
    are rendered from) and ``table2_measured.md`` are written.  Ctrl-C leaves the finished
    rows; ``--resume`` runs only the runs the file lacks for the running code version and row
    schema, ``--allow-stale`` also reuses rows of other versions (the table's footnote counts
    them).  ``figures --resume`` makes only the figures not made by the running code version.

``deform bench table2|table3 --render-only [--out DIR]``
    runs nothing: renders the table from ``DIR/table2_rows.json`` (``table3_rows.json``; ``DIR``
    defaults to ``docs/results``) and rewrites the block between ``<!-- table2:begin -->`` and
    ``<!-- table2:end -->`` (``table3:...``) of ``DIR/table2.md`` (``table3.md``).

``deform scenarios [--render DIR]``
    lists the built-in scenarios (``--render``: a picture of each).

``deform policies``
    lists the registered policies.

``deform diagnose --scenario S --seed K [--policy P] [--out DIR]``
    runs one episode and prints where the team stalled and why (:mod:`deform_lab.diagnose`).

``deform train ppo|bc|dagger|rllib --scenario S [--scenario T ...] --seed K --out models/NAME ...``
    trains a shared-policy network (:mod:`deform_train.ppo`, :mod:`deform_train.imitation`) and writes
    ``models/NAME.zip`` (evaluate it with ``--policy sb3:models/NAME.zip``) and ``NAME.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

__all__ = ["main", "run_episode"]


class _TargetShapeError:
    """A rollout hook: the label-free shape error (m) against the formation the policy reports,
    every step it reports one with a name and a heading."""

    def __init__(self) -> None:
        self.errors: list[float] = []

    def on_step(self, env: Any, step: Any) -> None:
        from deform_env.formations import label_free_error

        tf = step.target
        if tf and "name" in tf and "heading" in tf:
            self.errors.append(label_free_error(env.world.positions, env.library[tf["name"]], tf["heading"]))


def run_episode(
    scenario: str,
    policy: str,
    seed: int,
    num_robots: int | None = None,
    max_cycles: int | None = None,
    out: str | None = None,
    video: str | None = None,
    report: str | None = None,
    camera: str = "follow",
    size: tuple[int, int] = (1280, 720),
    progress: bool = False,
) -> dict[str, Any]:
    """Run one episode of ``policy`` on ``scenario`` and return its metrics.

    With ``out`` it also writes ``<scenario>.png`` (trajectories), ``<scenario>.mp4`` (the
    video) and ``<scenario>_report.png`` into that folder; ``video`` and ``report`` give those
    paths explicitly (``.mp4`` or ``.gif``).  ``mean_target_shape_error`` is the label-free
    shape error (m) against the formation the policy reports as its target, when it reports one.

    ``formations`` is the policy's own formation history when it reports one
    (``formation_history()``), otherwise the sequence of library shapes the team was seen in.
    """
    import numpy as np

    from deform_env import parallel_env
    from deform_env.figures import EpisodeTrace, plot_episode, plot_report
    from deform_env.registry import make_policy
    from deform_env.rollout import ProgressBar, rollout
    from deform_env.video import VideoRecorder

    name = Path(str(scenario)).stem if str(scenario).endswith((".json", ".toml", ".yaml", ".yml")) else str(scenario)
    if out is not None:
        video = video or str(Path(out) / f"{name}.mp4")
        report = report or str(Path(out) / f"{name}_report.png")
    rendering = video is not None
    env = parallel_env(scenario=scenario, num_robots=num_robots, max_cycles=max_cycles, render_mode="rgb_array" if rendering else None,
                       camera=camera, render_size=size)
    shape = _TargetShapeError()
    hooks: list[Any] = [shape]
    trace = EpisodeTrace() if report else None
    recorder = VideoRecorder(video) if video else None
    hooks += [h for h in (trace, recorder) if h is not None]
    if progress:
        hooks.append(ProgressBar(f"{policy} on {name}, seed {seed}"))
    ep = rollout(env, make_policy(policy), seed, hooks=hooks)
    metrics = dict(ep.metrics)
    if shape.errors:
        metrics["mean_target_shape_error"] = float(np.mean(shape.errors))
    if ep.policy_formations is not None:
        metrics["observed_formations"], metrics["formations"] = metrics["formations"], ep.policy_formations
    metrics.update(policy=policy, seed=seed, policy_ms_per_step=ep.policy_ms_mean)
    title = f"{policy} on {scenario}, seed {seed}"
    if out is not None:
        metrics["picture"] = str(plot_episode(env, Path(out) / f"{name}.png", title=title))
    if recorder is not None:
        metrics["video"], metrics["video_frames"] = str(recorder.path), recorder.frames
    if trace is not None:
        metrics["report"] = str(plot_report(trace, env, report, title=title))
    env.close()
    return metrics


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--size must look like 1280x720, got {text!r}") from None
    if min(w, h) < 64:
        raise argparse.ArgumentTypeError(f"--size must be at least 64x64, got {text!r}")
    return w, h


def _positive_int(text: str) -> int:
    """An argparse type: an integer of at least 1."""
    try:
        k = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if k < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {k}")
    return k


def _print_metrics(m: dict[str, Any]) -> None:
    keys = [
        "scenario", "policy", "seed", "num_robots", "success", "reached_goal", "time", "collisions",
        "robot_obstacle_collisions", "robot_robot_collisions", "min_obstacle_clearance", "min_robot_clearance",
        "mean_path_length", "guidance_path_length", "mean_shape_error", "mean_target_shape_error",
        "formations", "policy_ms_per_step", "picture", "video", "video_frames", "report",
    ]
    for k in keys:
        if k in m:
            v = m[k]
            if isinstance(v, float):
                v = f"{v:.3f}"
            elif isinstance(v, list):
                v = " -> ".join(map(str, v))
            print(f"{k:>26}: {v}")


def _cmd_run(a: argparse.Namespace) -> int:
    from deform_env.scenarios import ScenarioError

    from .evaluation import json_safe

    try:
        m = run_episode(a.scenario, a.policy, a.seed, a.num_robots, a.max_cycles, a.out, a.video, a.report, a.camera, a.size,
                        progress=not (a.json or a.quiet))
    except (ScenarioError, ValueError) as e:
        print(f"deform run: error: {e}", file=sys.stderr)
        return 2
    if a.json:
        print(json.dumps(json_safe(m)))
    else:
        _print_metrics(m)
    return 0


def _cmd_scenarios(a: argparse.Namespace) -> int:
    from deform_env.scenarios import describe_scenarios

    rows = describe_scenarios()
    width = max(len(n) for n, _ in rows)
    for name, desc in rows:
        print(f"{name:<{width}}  {desc}")
    if a.render:
        from deform_env import parallel_env
        from deform_env.rendering import plot_scenario

        for name, _ in rows:
            env = parallel_env(scenario=name)
            env.reset(seed=0)
            p = plot_scenario(env.scenario, Path(a.render) / f"{name}.png", env.world.positions, env.path.points)
            print(f"wrote {p}")
            env.close()
    return 0


def _write_eval_outputs(out: Path, rows: list[dict[str, Any]]) -> str:
    import csv

    from .evaluation import aggregate, format_table, json_safe

    table = format_table(aggregate(rows))
    stale = sum(bool(r.get("stale")) for r in rows)
    if stale:
        table += f"\n\n{stale} of {len(rows)} rows were made by another code version (--allow-stale)."
    (out / "rows.json").write_text(json.dumps(json_safe(rows), indent=1))
    keys = sorted({k for r in rows for k in r if k != "traceback"})
    with open(out / "rows.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in keys})
    (out / "table.md").write_text(table + "\n")
    return table


_RAY_HELP = 'run each episode as a Ray task: no ADDRESS starts a local Ray, "auto" joins this machine\'s cluster, "ray://HOST:PORT" a remote one (pip install "deform-env[ray]")'


def _backend(a: argparse.Namespace) -> dict:
    """``evaluate``'s backend arguments from ``--ray [ADDRESS]`` (absent: the local pool)."""
    ray = getattr(a, "ray", None)
    if ray is None:
        return {}
    return {"backend": "ray", "ray_address": None if ray == "local" else ray}


def _mapper(a: argparse.Namespace):
    """The episode mapper of ``deform train bc|dagger --ray [ADDRESS]`` (None: local processes)."""
    ray = getattr(a, "ray", None)
    if ray is None:
        return None
    from functools import partial

    from .ray_backend import ray_map

    return partial(_ray_mapper, ray_map, None if ray == "local" else ray)


def _ray_mapper(ray_map, address, fn, jobs, workers):
    return ray_map(fn, jobs, workers, address)


def _cmd_eval(a: argparse.Namespace) -> int:
    from deform_env.parallel import interruptible

    from .evaluation import RowsFile, aggregate, evaluate, format_table

    seeds = range(a.seed_start, a.seed_start + a.episodes)
    out = Path(a.out) if a.out else None
    rows_file = out / "rows.jsonl" if out else None
    try:
        with interruptible():
            rows = evaluate(a.policy, a.scenario, seeds, num_robots=a.num_robots, workers=a.workers, max_cycles=a.max_cycles,
                            rows_file=rows_file, resume=a.resume, allow_stale=a.allow_stale, **_backend(a))
    except ValueError as e:
        print(f"deform eval: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if out is None:
            raise
        _, rows = RowsFile(rows_file).read()
        _write_eval_outputs(out, rows)
        print(f"\ninterrupted: {len(rows)} finished rows are in {rows_file}; run the same command with --resume to complete it", file=sys.stderr)
        return 130
    table = format_table(aggregate(rows))
    failed = [r for r in rows if not r["ok"]]
    for r in failed:
        print(f"failed: {r['policy']} on {r['scenario']} seed {r['seed']}: {r['error']}", file=sys.stderr)
    if out:
        table = _write_eval_outputs(out, rows)
        print(table)
        print(f"wrote {rows_file}, {out / 'rows.csv'}, {out / 'rows.json'}, {out / 'table.md'}")
    else:
        print(table)
    return 0


def _cmd_bench(a: argparse.Namespace) -> int:
    from deform_env.parallel import interruptible

    from . import paper_figures, paper_tables

    if a.which == "figures":
        if a.render_only:
            print("deform bench figures: --render-only is for table2 and table3", file=sys.stderr)
            return 2
        out = a.out or "docs/results"
        paths = paper_figures.figures(out, resume=a.resume)
        for p in paths:
            print(f"wrote {p}")
        if a.resume and not paths:
            print(f"every figure in {out} was made by this code version ({paper_figures.FIGURE_VERSIONS}); nothing to do")
        return 0
    if a.render_only:
        try:
            doc, text, changed = paper_tables.render_doc_table(a.which, a.out or "docs/results", a.policy)
        except (OSError, ValueError) as e:
            print(f"deform bench {a.which} --render-only: error: {e}", file=sys.stderr)
            return 2
        print(text)
        print(f"wrote {doc}" if changed else f"{doc} already matches its rows")
        return 0
    if a.reuse:
        print(f"deform bench {a.which}: --reuse FILE.json is deprecated and goes in the next release; use --out DIR --resume "
              f"(DIR/{a.which}_rows.jsonl holds every finished run)", file=sys.stderr)
    rows_file = Path(a.out) / (paper_tables.TABLE2_ROWS if a.which == "table2" else paper_tables.TABLE3_ROWS) if a.out else None
    try:
        with interruptible():
            if a.which == "table2":
                pols = a.policy or list(paper_tables.TRANSITION_POLICIES)
                unknown = [p for p in pols if p not in paper_tables.TRANSITION_POLICIES]
                if unknown:
                    raise SystemExit(f"deform bench table2: unknown --policy {unknown}; known: {', '.join(paper_tables.TRANSITION_POLICIES)}")
                text = paper_tables.table2(pols, repeats=a.repeats, workers=a.workers, out=a.out, reuse=a.reuse, resume=a.resume,
                                           allow_stale=a.allow_stale, progress=sys.stderr.isatty(), **_backend(a))
            else:
                text = paper_tables.table3(a.policy or paper_tables.TABLE3_POLICIES, episodes=a.episodes, workers=a.workers, out=a.out,
                                           reuse=a.reuse, resume=a.resume, allow_stale=a.allow_stale, **_backend(a))
    except (ValueError, RuntimeError, OSError) as e:
        print(f"deform bench {a.which}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if rows_file is None:
            raise
        print(f"\ninterrupted: the finished runs are in {rows_file}; run the same command with --resume to complete the sweep", file=sys.stderr)
        return 130
    print(text)
    if a.out:
        path = Path(a.out) / f"{a.which}_measured.md"
        path.write_text(text + "\n")
        print(f"wrote {rows_file}, {Path(a.out) / f'{a.which}_rows.json'} and {path}")
    return 0


def _cmd_train(a: argparse.Namespace) -> int:
    scenarios = a.scenario or ["random_corridor"]
    if a.algo == "ppo":
        from deform_env.rewards import RewardConfig
        from deform_train.ppo import train_ppo

        if len(scenarios) != 1:
            raise SystemExit("deform train ppo: give one --scenario (a generated family such as random_corridor varies the world)")
        engine = a.engine or ("copies" if a.subprocess else "vector")
        if a.subprocess and engine == "vector":
            raise SystemExit("deform train ppo: --subprocess runs env copies in child processes; it needs --engine copies")
        path = train_ppo(scenarios[0], int(float(a.timesteps)), a.seed, a.out, copies=a.copies, subprocess=a.subprocess, engine=engine,
                         tensorboard=a.tensorboard, init_from=a.init_from, checkpoint_every=int(float(a.checkpoint_every)),
                         progress_bar=not a.no_progress, max_cycles=a.max_cycles,
                         rewards=RewardConfig(per_robot=a.per_robot_reward, w_collision=a.collision_penalty), features=a.features,
                         threads=a.threads, dynamics=a.dynamics, ray_directions=a.ray_directions)
    elif a.algo == "rllib":
        try:
            from deform_train.rllib import train_rllib

            path = train_rllib(scenarios[0], a.iterations, a.seed, a.out, max_cycles=a.max_cycles, batch=a.batch, num_cpus=a.workers)
        except ImportError as e:
            print(f"deform train rllib: RLlib is not importable here ({e}); it needs its own environment: make rllib-venv (README, 'RLlib')", file=sys.stderr)
            return 2
        print(f"wrote {path} (evaluate it with --policy rllib:{path})")
        return 0
    elif a.algo == "bc":
        from deform_train.imitation import train_bc

        path = train_bc(scenarios, a.episodes, a.seed, a.out, epochs=a.epochs, workers=a.workers, max_cycles=a.max_cycles, mapper=_mapper(a),
                        net=a.net, near_weight=a.near_weight, lr_final=a.lr_final, features=a.features or "ego-v1")
    else:
        from deform_train.imitation import train_dagger

        path = train_dagger(scenarios, a.rounds, a.episodes_per_round, a.seed, a.out, init_from=a.init_from, bc_episodes=a.episodes,
                            workers=a.workers, max_cycles=a.max_cycles, schedule=a.beta_schedule, beta0=a.beta0, data=a.data, mapper=_mapper(a),
                            net=a.net, near_weight=a.near_weight, bc_epochs=a.epochs, epochs=a.round_epochs, lr_final=a.lr_final, features=a.features,
                            safe=a.safe_rounds)
    print(f"wrote {path} and {Path(path).with_suffix('.json')}")
    return 0


def _cmd_policies(a: argparse.Namespace) -> int:
    from deform_env.registry import registered_policies, registered_prefixes
    from deform_policies.learned import pretrained_info, pretrained_names

    entries = list(registered_policies().values()) + list(registered_prefixes().values())
    rows = [(e.usage, e.description) for e in entries]
    for name in pretrained_names():
        info = pretrained_info(name)
        what = f"the mean of {', '.join(info['members'])}" if info.get("members") else "a shipped model"
        rows.append((f"pretrained:{name}", f"{what}: {info.get('net', '?')} for {info.get('num_robots', '?')} robots, "
                                           f"trained on {', '.join(dict.fromkeys(info.get('scenarios', []))) or '?'}"))
    rows += [("module:factory", "your own policy factory (its module importable: on sys.path, e.g. PYTHONPATH=.)")]
    width = max(len(k) for k, _ in rows)
    for key, desc in rows:
        print(f"{key:<{width}}  {desc}")
    return 0


def _cmd_diagnose(a: argparse.Namespace) -> int:
    from .diagnose import diagnose

    r = diagnose(a.scenario, a.seed, a.policy, a.num_robots, a.out, a.max_cycles)
    m = r["metrics"]
    print(f"{a.policy} on {a.scenario}, seed {a.seed}: success {m.get('success')}, reached goal {m.get('reached_goal')}, "
          f"{m.get('time')} s, {m.get('collisions')} collisions")
    print(f"assignments: {', '.join(f'{t} s ({why})' for t, why in r['assign_log']) or 'none'}")
    for st in r["stalls"]:
        print(st.describe())
    if not r["stalls"]:
        print("no stall")
    if "cause" in r:
        c = r["cause"]
        print(f"cause: {c['cause']}" + (f" (robot {c['robot']})" if c["robot"] is not None else ""))
    if "report" in r:
        print(f"wrote {r['report']} and the trace and video beside it")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``deform`` command line: one subcommand per task, each with its handler as ``func``."""
    p = argparse.ArgumentParser(prog="deform", description="deform-env: formation reconfiguration of robot teams")
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run one episode and print its metrics")
    r.add_argument("--scenario", default="corridor", help="built-in name or a scenario file")
    r.add_argument("--policy", default="path-follower", help="registry key or module:factory")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--num-robots", type=int, default=None)
    r.add_argument("--max-cycles", type=int, default=None)
    r.add_argument("--json", action="store_true", help="print the metrics as one JSON object (no progress bar)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--out", default=None, help="directory for the trajectory picture, the video and the report")
    r.add_argument("--video", default=None, help="write the episode as a video: PATH.mp4 (or .gif), 10 frames/s = real time")
    r.add_argument("--report", default=None, help="write the multi-panel episode report: PATH.png")
    r.add_argument("--camera", choices=["follow", "world"], default="follow", help="video framing: follow the team (default) or the whole world")
    r.add_argument("--size", type=_size, default=(1280, 720), help="video frame size, WIDTHxHEIGHT (default 1280x720)")
    r.set_defaults(func=_cmd_run)
    e = sub.add_parser("eval", help="evaluate policies over scenarios and seeds")
    e.add_argument("--policy", action="append", required=True, help="registry key or module:factory (repeatable)")
    e.add_argument("--scenario", action="append", required=True, help="scenario name or file (repeatable)")
    e.add_argument("--episodes", type=int, default=20, help="seeds per (policy, scenario)")
    e.add_argument("--seed-start", type=int, default=0)
    e.add_argument("--num-robots", type=int, default=4)
    e.add_argument("--max-cycles", type=int, default=None)
    e.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    e.add_argument("--out", default=None, help="directory for rows.jsonl (written as episodes finish), rows.csv, rows.json and table.md")
    e.add_argument("--resume", action="store_true", help="complete the sweep in --out: run only the episodes rows.jsonl lacks")
    e.add_argument("--allow-stale", action="store_true", help="with --resume: reuse rows of another code version too (marked stale)")
    e.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS", help=_RAY_HELP)
    e.set_defaults(func=_cmd_eval)
    b = sub.add_parser("bench", help="reproduce the paper's tables")
    b.add_argument("which", choices=["table2", "table3", "figures"])
    b.add_argument("--repeats", type=int, default=5, help="table2: runs per transition")
    b.add_argument("--episodes", type=int, default=20, help="table3: seeds per scenario and method")
    b.add_argument("--workers", type=int, default=None)
    b.add_argument("--out", default=None, help="directory for the rows and the measured table")
    b.add_argument("--policy", action="append", default=None, help="table2/table3: only these methods (repeatable; default: all)")
    b.add_argument("--resume", action="store_true",
                   help="table2/table3: complete the sweep in --out: run only the runs OUT/WHICH_rows.jsonl lacks for this code version; "
                        "figures: make only the figures not made by this code version")
    b.add_argument("--allow-stale", action="store_true", help="table2/table3: also reuse rows of other code versions (the table marks them)")
    b.add_argument("--reuse", default=None,
                   help="table2/table3 (deprecated: use --out DIR --resume): rows JSON of an earlier run; runs it holds are not repeated "
                        "(rows of another code version only with --allow-stale)")
    b.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS", help="table2/table3: " + _RAY_HELP)
    b.add_argument("--render-only", action="store_true",
                   help="table2/table3: run nothing; rewrite the generated block of OUT/WHICH.md from OUT/WHICH_rows.json (OUT: --out, default docs/results)")
    b.set_defaults(func=_cmd_bench)
    t = sub.add_parser("train", help="train a shared policy: PPO, behaviour cloning or DAgger")
    t.add_argument("algo", choices=["ppo", "bc", "dagger", "rllib"])
    t.add_argument("--scenario", action="append", default=None, help="scenario (repeatable for bc/dagger; default random_corridor)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", required=True, help="model path without .zip, e.g. models/ppo_corridor")
    t.add_argument("--timesteps", default="1e6", help="ppo: robot-steps to train")
    t.add_argument("--copies", type=int, default=4, help="ppo: env copies (each gives N slots)")
    t.add_argument("--subprocess", action="store_true", help="ppo: run each env copy in its own process (--engine copies)")
    t.add_argument("--engine", choices=["vector", "copies"], default=None,
                   help="ppo: the copies as the worlds of one vector env in this process (vector, the default) or as separate envs (copies)")
    t.add_argument("--threads", type=_positive_int, default=2,
                   help="ppo: threads of the vector engine's compiled step (pymunk and the rays of the worlds; same results on any number)")
    t.add_argument("--dynamics", choices=["pymunk", "kinematic"], default="pymunk",
                   help="ppo: the worlds' physics: pymunk (the default) or kinematic (the same robot model in one compiled call; "
                        "pymunk's poses while nothing touches, close to them with contacts; faster)")
    t.add_argument("--ray-directions", choices=["exact", "rotated"], default="exact",
                   help="ppo: the rays' directions: exact (the default) or rotated (the heading's turned by each ray's offset, "
                        "ranges within rounding of the exact ones; faster)")
    t.add_argument("--tensorboard", default=None, help="ppo: TensorBoard log directory")
    t.add_argument("--checkpoint-every", default="1e5", help="ppo: robot-steps between checkpoints (0: none)")
    t.add_argument("--init-from", default=None, help="ppo/dagger: start from this model (e.g. a BC model)")
    t.add_argument("--no-progress", action="store_true", help="ppo: no progress bar")
    t.add_argument("--collision-penalty", type=float, default=1.0, help="ppo: reward weight of a collision event")
    t.add_argument("--per-robot-reward", action="store_true", help="ppo: each robot its own progress and collision terms")
    t.add_argument("--episodes", type=int, default=20, help="bc/dagger: expert episodes for behaviour cloning")
    t.add_argument("--epochs", type=int, default=30, help="bc/dagger: passes over the demonstrations (dagger: of the first fit)")
    t.add_argument("--round-epochs", type=int, default=10, help="dagger: passes over the aggregated data after each round")
    t.add_argument("--net", default="mlp", choices=["mlp", "deepsets", "deepsets-conv"], help="bc/dagger: the learner network (deform_policies.encoders; dagger: unless --init-from)")
    t.add_argument("--features", default=None, choices=["ego-v1", "ego-v2"],
                   help="ppo/bc/dagger: the learner's feature map (deform_policies.features; ego-v2 points each robot round seen "
                        "obstacles to its look-ahead point; default: --init-from's, else ego-v1)")
    t.add_argument("--safe-rounds", action="store_true",
                   help="dagger: the learner drives its rounds through the safety filter (as safe: deploys it); the expert still labels every step")
    t.add_argument("--near-weight", type=float, default=0.0, help="bc/dagger: extra weight of samples within 0.6 m of a teammate or an obstacle (0: none)")
    t.add_argument("--lr-final", type=float, default=None,
                   help="bc/dagger: let each fit's learning rate (1e-3) fall linearly to this value by its last batch (default: constant)")
    t.add_argument("--rounds", type=int, default=3, help="dagger: rounds")
    t.add_argument("--episodes-per-round", type=int, default=4, help="dagger: learner episodes per round")
    t.add_argument("--beta-schedule", default="exponential", choices=["exponential", "linear", "constant", "none"], help="dagger: how the expert's share of the driving falls over the rounds")
    t.add_argument("--beta0", type=float, default=0.5, help="dagger: the schedule's first value")
    t.add_argument("--iterations", type=int, default=10, help="rllib: PPO iterations")
    t.add_argument("--batch", type=int, default=4000, help="rllib: env steps per iteration")
    t.add_argument("--data", default=None, help="dagger: directory of the aggregated data set (default OUT_data/); a rerun resumes from it")
    t.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS", help="bc/dagger: the expert and learner episodes as Ray tasks (see deform eval --ray)")
    t.add_argument("--workers", type=int, default=None, help="bc/dagger: processes for the episodes")
    t.add_argument("--max-cycles", type=int, default=None, help="episode length cap, steps")
    t.set_defaults(func=_cmd_train)
    s = sub.add_parser("scenarios", help="list the built-in scenarios")
    s.add_argument("--render", default=None, help="directory to write a picture of each scenario")
    s.set_defaults(func=_cmd_scenarios)
    d = sub.add_parser("diagnose", help="trace where and why an episode stalled")
    d.add_argument("--scenario", default="obstacle_rich")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--policy", default="deform")
    d.add_argument("--num-robots", type=int, default=4)
    d.add_argument("--max-cycles", type=int, default=None)
    d.add_argument("--out", default=None, help="directory for the trace, the report and the video")
    d.set_defaults(func=_cmd_diagnose)
    pl = sub.add_parser("policies", help="list the registered policies")
    pl.set_defaults(func=_cmd_policies)
    return p


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    _fresh_kernels()
    return int(a.func(a))


def _fresh_kernels() -> None:
    """Drop a kernel cache built from older sources before any kernel loads (an editable
    checkout edited since; :func:`deform_lab.numba_cache.refresh`), quietly: a cache elsewhere
    (``NUMBA_CACHE_DIR``) is the user's to keep."""
    import warnings

    from .numba_cache import refresh

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if refresh():
            print("deform: the compiled kernels' sources changed; their cache was removed (the first calls compile)", file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
