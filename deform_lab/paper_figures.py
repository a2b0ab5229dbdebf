"""The paper's figures, reproduced: ``deform bench figures [--out docs/results] [--resume]``.

Fig. 6 (e_sim over time during P1 -> P2, every method of Table II), Fig. 8 (the expert's
trajectories with formation outlines in ``obstacle_rich``), Fig. 9b (e_dist over time in the
corridor, formation switches marked) and each baseline's corridor run.  Each episode runs
through :func:`deform_env.rollout.rollout` with the convergence runs' error sampler
(:class:`deform_lab.paper_tables.FormationErrors`), and ``OUT/figures_versions.json`` records
which code version and numerics made each figure, so ``--resume`` remakes only the others.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from deform_env import parallel_env
from deform_env.provenance import row_stamp, stamp_label
from deform_env.registry import make_policy
from deform_env.rollout import rollout

from .paper_tables import FormationErrors, _open_start

__all__ = ["figures", "FIGURE_VERSIONS", "BASELINE_FIGURE_POLICIES"]

#: which code version made each figure of :func:`figures` (``OUT/figures_versions.json``)
FIGURE_VERSIONS = "figures_versions.json"


def _record(policy: str, scenario: Any, seed: int, max_cycles: int | None = None, **options: Any):
    """Run one episode, sampling every 0.5 s: times, E_dist and E_sim against the own target, formation names."""
    env = parallel_env(scenario=scenario, num_robots=4, max_cycles=max_cycles)
    errors = FormationErrors(5)
    rollout(env, make_policy(policy, **options), seed, hooks=[errors])
    return env, errors.rec


BASELINE_FIGURE_POLICIES = ("park", "quan", "convex-region", "orca", "deform-no-reconfig", "deform-no-assign", "deform-no-refine")


def figures(out: str = "docs/results", baselines: bool = True, resume: bool = False) -> list[Path]:
    """Fig. 6 (e_sim during P1 -> P2, every method of Table II), Fig. 8 (trajectories in
    obstacle_rich), Fig. 9b (e_dist in the corridor with the formation switches marked) and,
    with ``baselines``, each baseline's corridor run (seed 0) in ``baselines/corridor_<key>.png``.

    Every figure made is recorded at once in ``OUT/figures_versions.json`` (file -> the code
    version that made it); with ``resume`` a figure whose file exists and was made by the
    running code version is not made again.  Returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from deform_env.rendering import plot_episode

    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    versions_path = outdir / FIGURE_VERSIONS
    made = json.loads(versions_path.read_text()) if versions_path.exists() else {}
    now = stamp_label(row_stamp())  # the code version and numerics that made a figure
    paths: list[Path] = []

    def todo(path: Path) -> bool:
        return not (resume and path.exists() and made.get(path.relative_to(outdir).as_posix()) == now)

    def done(path: Path) -> None:
        made[Path(path).relative_to(outdir).as_posix()] = now
        tmp = versions_path.with_name(versions_path.name + ".tmp")
        tmp.write_text(json.dumps(made, indent=1, sort_keys=True) + "\n")
        tmp.replace(versions_path)
        paths.append(Path(path))

    if todo(path := outdir / "fig6_esim_p1_p2.png"):
        sc = _open_start("line")
        fig, ax = plt.subplots(figsize=(6, 3.2))
        for key in ("deform", "deform-released", "deform-no-assign", "park", "quan", "orca"):  # the others equal the expert here
            _, rec = _record(key, sc, 0, max_cycles=300, target_formation="triangle")
            ax.plot(rec["t"], rec["e_sim"], label=key)
        ax.axhline(0.02, color="0.5", ls=":", lw=1, label="threshold 0.02")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("e_sim (squared weights)")
        ax.set_title("Fig. 6: formation similarity error during P1 -> P2", fontsize=9)
        ax.legend(fontsize=8)
        fig.savefig(path, dpi=120, bbox_inches="tight")
        plt.close(fig)
        done(path)

    if todo(path := outdir / "fig8_obstacle_rich.png"):
        env, _ = _record("deform", "obstacle_rich", 0)
        done(plot_episode(env, path, title="Fig. 8: DEFORM in obstacle_rich, seed 0"))

    if todo(path := outdir / "fig9b_edist_corridor.png"):
        env, rec = _record("deform", "corridor", 0)
        fig, ax = plt.subplots(figsize=(6, 3.2))
        ax.plot(rec["t"], rec["e_dist"], color="tab:blue")
        for k in range(1, len(rec["t"])):
            if rec["formation"][k] != rec["formation"][k - 1]:
                ax.axvline(rec["t"][k], color="tab:red", ls="--", lw=0.8)
                ax.text(rec["t"][k], ax.get_ylim()[1] * 0.92, rec["formation"][k], fontsize=7, rotation=90, va="top")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("e_dist (m)")
        ax.set_title("Fig. 9b: formation distance error in the corridor (switches dashed)", fontsize=9)
        fig.savefig(path, dpi=120, bbox_inches="tight")
        plt.close(fig)
        done(path)
    if baselines:
        (outdir / "baselines").mkdir(exist_ok=True)
        for key in BASELINE_FIGURE_POLICIES:
            if todo(path := outdir / "baselines" / f"corridor_{key}.png"):
                env, _ = _record(key, "corridor", 0)
                done(plot_episode(env, path, title=f"{key} in the corridor, seed 0 ({env.steps * env.physics_config.dt:.0f} s)"))
    return paths
