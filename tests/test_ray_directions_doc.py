"""The README's figures of ``ray_directions="rotated"`` are rendered from the committed rows
of ``benchmarks/ray_directions_check.py --out`` (``docs/results/ray_directions/check.json``)."""

from __future__ import annotations

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROWS = ROOT / "docs" / "results" / "ray_directions" / "check.json"
BEGIN, END = "<!-- ray-directions:begin -->", "<!-- ray-directions:end -->"


def _n(x: float) -> str:
    return f"{x:,.0f}".replace(",", " ")


def render() -> str:
    d = json.loads(ROWS.read_text())
    rows, prov = d["rows"], d["provenance"]
    p = {k: sum(r["poses"][k] for r in rows) for k in ("rays", "differ")}
    e = {k: sum(r["episodes"][k] for r in rows) for k in ("observations", "observations_differ", "values", "values_differ")}
    worst = max(rows, key=lambda r: r["poses"]["max_abs_m"])
    rel = max(rows, key=lambda r: r["poses"]["max_rel"])
    worst_obs = max(r["episodes"]["max_abs"] for r in rows)
    names = ", ".join(f"`{r['scenario']}`" for r in rows)
    lo, hi = (int(x) for x in rows[0]["seeds"].split(":"))
    by = f", by {worst_obs:.1e} at most" if worst_obs > 0 else ""
    return (f"From [`check.json`](docs/results/ray_directions/check.json) (code version `{prov['code_version']}`; {names}, seeds "
            f"{lo} to {hi - 1}; `python benchmarks/ray_directions_check.py {' '.join(d['argv'])}`): at random poses of 8 robots (headings "
            f"up to 20 whole turns), {_n(p['differ'])} of {_n(p['rays'])} ranges differed from the exact ones, by "
            f"{worst['poses']['max_abs_m']:.1e} m at most (in `{worst['scenario']}`; relatively {rel['poses']['max_rel']:.1e} at most, in "
            f"`{rel['scenario']}`); over the same seeds' episodes of 4 robots with random actions, "
            f"{_n(e['observations_differ'])} of {_n(e['observations'])} steps' float32 observations differed in any value "
            f"({_n(e['values_differ'])} of {_n(e['values'])} values){by}.")


def test_the_readme_ray_direction_figures_match_their_rows():
    text = (ROOT / "README.md").read_text()
    m = re.search(re.escape(BEGIN) + r"\n(.*?)\n" + re.escape(END), text, re.S)
    assert m, "README.md lacks the ray-directions markers"
    assert m.group(1) == render(), "README's ray-direction figures differ from docs/results/ray_directions/check.json: paste render() between the markers"
