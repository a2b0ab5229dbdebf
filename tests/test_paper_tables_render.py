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
