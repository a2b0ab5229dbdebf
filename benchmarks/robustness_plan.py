"""The robustness sweep's plan and rows: the profiles, the groups of worlds and seeds, the
rows files (one per group, JSON lines) and the Wilson interval.  Shared by
``benchmarks/expert_robustness.py`` (which runs the sweep), ``robustness_report.py`` (which
reports it) and ``trace_failures.py`` (which traces its failures).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "docs" / "results" / "robustness" / "sweep"
DEFAULT_DOC = ROOT / "docs" / "results" / "robustness.md"
BEGIN, END = "<!-- sweep:begin -->", "<!-- sweep:end -->"
#: in the order they run: every batch of the first before any of the second
POLICIES = {"deform": "the paper profile, the default", "deform-released": "released-code profile", "deform-literal": "the paper's method as written"}
#: the profiles the plan runs unless ``--policy`` names others (the robustness issue asks for these two)
PLANNED = ("deform", "deform-released")


@dataclass(frozen=True)
class Group:
    """One part of the sweep: worlds x seeds 0..seeds-1 at one team size; one rows file."""

    name: str
    title: str
    scenarios: tuple[str, ...]
    seeds: int
    num_robots: int


GROUPS = (
    Group("paper_worlds", "the paper's worlds", ("corridor", "obstacle_rich", "narrowing", "maze"), 20, 4),
    Group("generated", "generated families", ("random_corridor", "random_forest", "random_maze", "random_funnel"), 50, 4),
    Group("twelve_robots", "twelve robots", ("narrowing", "corridor"), 10, 12),
)


def wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval ``(low, high)`` of a success rate of ``k`` successes in ``n`` trials.

    ``z`` is the normal quantile (95 % by default): with ``p = k / n`` the interval is
    ``(p + z^2 / 2n -/+ z sqrt(p (1 - p) / n + z^2 / 4n^2)) / (1 + z^2 / n)``, clipped to [0, 1].
    Unlike the normal approximation it stays inside [0, 1] and is not empty at ``k = 0`` or
    ``k = n``.  ``(nan, nan)`` when ``n = 0``.  Example: ``wilson(18, 20)`` is about
    ``(0.699, 0.972)``.  The same formula as :func:`deform_env.metrics.wilson_interval`, which
    ``deform eval``'s tables use, so the two always agree.
    """
    from deform_env.metrics import wilson_interval

    return wilson_interval(int(k), int(n), z)


# ------------------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class Cell:
    """One (group, policy, world) of the plan and its seeds."""

    group: Group
    policy: str
    scenario: str
    seeds: tuple[int, ...]
    max_cycles: int | None

    def key(self, seed: int) -> tuple:
        """The :func:`deform_lab.evaluation.episode_key` of one of its episodes."""
        return (self.policy, self.scenario, int(seed), self.group.num_robots, self.max_cycles)


def plan(seeds: int | None = None, max_cycles: int | None = None, policies: Iterable[str] = PLANNED) -> list[Cell]:
    """Every cell of the sweep for ``policies`` (keys of :data:`POLICIES`, in its order; ``seeds``:
    seeds 0..seeds-1 in every group instead of the plan's)."""
    chosen = set(policies)
    return [Cell(g, p, s, tuple(range(seeds if seeds is not None else g.seeds)), max_cycles)
            for g in GROUPS for s in g.scenarios for p in POLICIES if p in chosen]


def rows_path(out: Path, group: Group) -> Path:
    return Path(out) / group.name / "rows.jsonl"


def read_group(out: Path, group: Group) -> tuple[dict | None, list[dict[str, Any]]]:
    from deform_lab.evaluation import RowsFile

    return RowsFile(rows_path(out, group)).read()


def sessions(out: Path, group: Group, counted: Iterable[tuple] | None = None) -> list[dict[str, Any]]:
    """The provenance records of the group's rows file, one per session that ran episodes into
    it (:meth:`~deform_lab.evaluation.RowsFile.sessions`).  With ``counted`` (episode keys),
    only the sessions that wrote the newest row of one of those episodes: the sessions whose
    rows were all run again later made none of the figures."""
    from deform_lab.evaluation import RowsFile, episode_key

    found = RowsFile(rows_path(out, group)).sessions()
    if counted is None:
        return [p for p, _ in found]
    wrote: dict[tuple, int] = {}  # episode key -> the session of its newest row
    for i, (_, rows) in enumerate(found):
        for r in rows:
            try:
                wrote[episode_key(r)] = i
            except (KeyError, TypeError, ValueError):
                continue
    used = {wrote[k] for k in counted if k in wrote}
    return [p for i, (p, _) in enumerate(found) if i in used]


def start_session(out: Path, group: Group, workers: int) -> None:
    """Append this session's provenance line (the code version, machine and workers of the rows
    that follow) to the group's rows file; a new file starts with it, as ``evaluate`` would."""
    import json

    from deform_env.provenance import provenance
    from deform_lab.evaluation import json_safe

    path = rows_path(out, group)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        f.write(json.dumps(json_safe({"provenance": provenance(workers)}), default=str) + "\n")
        f.flush()
        os.fsync(f.fileno())


def reusable(row: dict[str, Any], allow_stale: bool) -> bool:
    """Whether ``evaluate(..., resume=True)`` reuses this row instead of running its episode again
    (for planning the batches only: ``evaluate`` decides)."""
    from deform_env.provenance import is_current

    if not row.get("ok", True) and str(row.get("error", "")).startswith("WorkerLost"):
        return False
    return allow_stale or is_current(row)


def latest_rows(rows: Iterable[dict[str, Any]]) -> dict[tuple, dict[str, Any]]:
    """The last row written for each episode (the file is append-only: a rerun comes later)."""
    from deform_lab.evaluation import episode_key

    out: dict[tuple, dict[str, Any]] = {}
    for r in rows:
        try:
            out[episode_key(r)] = r
        except (KeyError, TypeError, ValueError):
            continue
    return out


def known_scenarios() -> set[str]:
    from deform_env.scenarios import SCENARIO_NAMES

    return set(SCENARIO_NAMES)


def _span(seeds: list[int]) -> str:
    return f"{seeds[0]}-{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1)) else ", ".join(map(str, seeds))
