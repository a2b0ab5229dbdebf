"""Tables II and III in docs/results are generated from the committed rows.

The blocks between ``<!-- table2:begin -->`` / ``<!-- table2:end -->`` of ``table2.md`` (and
``table3``) must equal what :func:`deform_lab.paper_tables.render_table2` / ``render_table3``
make of ``table2_rows.json`` / ``table3_rows.json``; nothing is run.  The marker helper
(:mod:`deform_lab.doc_blocks`) refuses a document without its markers.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from deform_lab.doc_blocks import read_block, replace_block, write_block
from deform_lab.paper_tables import render_doc_table, render_table2, render_table3

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"


@pytest.mark.parametrize("which, render", [("table2", render_table2), ("table3", render_table3)])
def test_the_documented_table_is_the_rendered_rows(which, render):
    rows = json.loads((RESULTS / f"{which}_rows.json").read_text())
    expected = render(rows)
    assert expected == render(rows)  # deterministic
    assert read_block(RESULTS / f"{which}.md", which) == expected, (
        f"docs/results/{which}.md does not match docs/results/{which}_rows.json; "
        f"rewrite its block with `deform bench {which} --render-only` (and check the prose quoting its numbers)"
    )


def test_render_only_rewrites_the_block_and_keeps_the_rest(tmp_path):
    rows = json.loads((RESULTS / "table3_rows.json").read_text())
    (tmp_path / "table3_rows.json").write_text(json.dumps(rows))
    (tmp_path / "table3.md").write_text("# title\n\nprose before\n\n<!-- table3:begin -->\nstale\n<!-- table3:end -->\n\nprose after\n")
    doc, text, changed = render_doc_table("table3", tmp_path)
    assert changed and doc == tmp_path / "table3.md"
    assert doc.read_text() == f"# title\n\nprose before\n\n<!-- table3:begin -->\n{text}\n<!-- table3:end -->\n\nprose after\n"
    assert render_doc_table("table3", tmp_path)[2] is False  # second time: nothing to change


def test_replace_block_replaces_only_between_the_markers():
    text = "a\n<!-- t:begin -->\nold\nlines\n<!-- t:end -->\nb <!-- u:begin -->x<!-- u:end -->\n"
    assert replace_block(text, "t", "new\n") == "a\n<!-- t:begin -->\nnew\n<!-- t:end -->\nb <!-- u:begin -->x<!-- u:end -->\n"
    assert replace_block(text, "u", "y") == "a\n<!-- t:begin -->\nold\nlines\n<!-- t:end -->\nb <!-- u:begin -->\ny\n<!-- u:end -->\n"


@pytest.mark.parametrize("text", [
    "no markers at all\n",
    "<!-- t:begin -->\nonly the begin\n",
    "<!-- t:end -->\nin the wrong order\n<!-- t:begin -->\n",
    "<!-- t:begin -->\n<!-- t:end -->\n<!-- t:begin -->\n<!-- t:end -->\n",
])
def test_missing_or_broken_markers_are_an_error_and_the_file_is_kept(tmp_path, text):
    with pytest.raises(ValueError, match="t:"):
        replace_block(text, "t", "new")
    doc = tmp_path / "doc.md"
    doc.write_text(text)
    with pytest.raises(ValueError, match="doc.md"):
        write_block(doc, "t", "new")
    assert doc.read_text() == text


@pytest.mark.parametrize("which", ["table2", "table3"])
def test_the_figures_the_discussion_quotes_are_the_rendered_rows(which):
    """The discussion's figures live in a generated block: a hand edit or rows committed
    without ``--render-only`` fails here."""
    from deform_lab.paper_findings import FINDINGS

    rows = json.loads((RESULTS / f"{which}_rows.json").read_text())
    assert read_block(RESULTS / f"{which}.md", f"{which}-findings") == FINDINGS[which](rows).strip("\n"), (
        f"the {which}-findings block of docs/results/{which}.md is not what its rows give: `deform bench {which} --render-only`")


def _t2(policy, start, target, t_dist, t_sim=None, seed=0, collisions=0):
    return {"policy": policy, "start": start, "target": target, "seed": seed, "t_conv_dist": t_dist,
            "t_conv_sim": t_dist if t_sim is None else t_sim, "collisions": collisions}


def test_table2_findings_count_wins_ties_and_losses():
    import itertools

    from deform_lab.paper_findings import SHAPES, table2_findings

    names = list(SHAPES.values())
    rows = []
    for a, b in itertools.permutations(names, 2):
        rows.append(_t2("deform", a, b, 4.0))
        rows.append(_t2("park", a, b, 5.0))
    rows = [r if not (r["policy"] == "park" and r["start"] == "line" and r["target"] == "column") else _t2("park", "line", "column", 3.0) for r in rows]
    rows = [r if not (r["policy"] == "park" and r["start"] == "column" and r["target"] == "line") else _t2("park", "column", "line", 4.04) for r in rows]
    rows.append(_t2("quan", "line", "triangle", None, collisions=1))
    text = table2_findings(rows)
    assert "DEFORM in 10 of 12 transitions; a rival is faster on P1→P4 (Park-style 3.00 s; DEFORM 4.00 s); within 0.05 s on P4→P1" in text
    assert "Quan-style in 1 of 1 runs (P1→P2 1 of 1)" in text and "**Runs with a collision:** Quan-style in 1 of 1 runs" in text
