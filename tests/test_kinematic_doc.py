"""The README's account of the kinematic dynamics against pymunk is rendered from the committed
rows of ``benchmarks/kinematic_validation.py --out`` (``docs/results/kinematic/validation_rows.jsonl``):
a hand edit, or rows that no longer say what the README says, fail here."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ROWS = ROOT / "docs" / "results" / "kinematic" / "validation_rows.jsonl"
BEGIN, END = "<!-- kinematic-validation:begin -->", "<!-- kinematic-validation:end -->"

sys.path.insert(0, str(ROOT / "benchmarks"))
import kinematic_validation  # noqa: E402


def _mm(x: float) -> str:
    return f"{100 * x:.1f} cm" if x >= 0.01 else f"{1000 * x:.2f} mm"


def render() -> str:
    rows = [json.loads(line) for line in ROWS.read_text().splitlines() if line.strip()]
    s = kinematic_validation.summary(rows)
    versions = sorted({r["code_version"] for r in rows})
    worlds = sorted({(r["scenario"], r["num_robots"]) for r in rows})
    seeds = sorted({r["seed"] for r in rows})
    steps = max(r["steps"] for r in rows)
    touched = [r for r in rows if r["first_contact"] is not None]
    gaps = np.array([r["max_position_gap_m"] for r in touched])
    world_list = ", ".join(f"`{w}` (N = {n})" for w, n in worlds)
    return "\n".join([
        f"From [`validation_rows.jsonl`](docs/results/kinematic/validation_rows.jsonl) (code version {', '.join(f'`{v}`' for v in versions)}; "
        f"{s['cases']} episodes: {world_list}, seeds {seeds[0]}-{seeds[-1]}, the `forward` and `steer` policies, up to {steps} steps, "
        f"pymunk's actions replayed open loop on the kinematic dynamics; `python benchmarks/kinematic_validation.py --seeds "
        f"{seeds[0]}:{seeds[-1] + 1} --steps {steps}`):",
        "",
        f"* without a contact on pymunk: {s['without_contact_identical']} of {s['without_contact']} episodes the same bit for bit (every "
        f"pose, observation, reward, termination and info);",
        f"* with contacts ({s['with_contact']} episodes): the poses are pymunk's until the first contact in "
        f"{s['with_contact'] - s['with_contact_differing_before_the_first_contact']} of {s['with_contact']}; the largest position gap of an "
        f"episode is {_mm(s['with_contact_median_position_gap_m'])} at the median, {_mm(float(np.percentile(gaps, 95)))} at the 95th "
        f"percentile and {_mm(s['with_contact_max_position_gap_m'])} at most ({int((gaps < 0.01).sum())} of {len(gaps)} under 1 cm, "
        f"{int((gaps < 1e-9).sum())} within 1e-9 m, i.e. to rounding); the "
        f"headings differ by {s['with_contact_max_heading_gap_rad']:.0e} rad at most (frictionless contacts do not turn a robot); the "
        f"collision event count is the same in {s['with_contact_same_event_count']} of {s['with_contact']} (at most "
        f"{s['with_contact_max_event_count_gap']} apart, a robot-robot event counting for both robots).",
    ])


def test_the_readme_kinematic_validation_matches_its_rows():
    text = (ROOT / "README.md").read_text()
    m = re.search(re.escape(BEGIN) + r"\n(.*?)\n" + re.escape(END), text, re.S)
    assert m, "README.md lacks the kinematic-validation markers"
    assert m.group(1) == render(), "README's kinematic validation differs from its rows: paste render() between the markers"


def test_every_row_is_of_one_code_version():
    rows = [json.loads(line) for line in ROWS.read_text().splitlines() if line.strip()]
    assert len({r["code_version"] for r in rows}) == 1
