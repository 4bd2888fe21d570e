"""Markdown tables through a GFM table parser (markdown-it-py, the CommonMark parser with
its GFM table rule): every row of every generated table has the header's cell count, and
a cell renders in a table as its Markdown renders outside one."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from markdown_it import MarkdownIt
from markdown_it.rules_block.table import escapedSplit

from analyzer.errors import AnalyzerError
from analyzer.report.markdown import TableError, escape_cell, table

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
MD = MarkdownIt("commonmark").enable("table")
EVEN_ESCAPE_PIPE = re.compile(r"(?<!\\)(?:\\\\)+\|")
"""A pipe after an even run of backslashes: markdown-it reads it as escaped, cmark-gfm
(GitHub) as a cell boundary; a table that renders alike in both has none."""


def source_cells(line: str) -> int:
    """Cells of a table row as the parser splits it (before it pads or cuts the row to
    the header's count): its own splitter, enclosing pipes dropped as it drops them."""
    cells = escapedSplit(line.strip())
    if cells and cells[0] == "":
        cells.pop(0)
    if cells and cells[-1] == "":
        cells.pop()
    return len(cells)


def parsed_tables(text: str) -> list[dict]:
    """Each table of ``text``: ``header`` cell count, the cell ``counts`` of its source
    rows (header first), its source ``lines``, and per row its cells as the parser reads
    them (``texts``: Markdown, escaped pipes unescaped) and renders them (``cells``: HTML)."""
    lines = text.splitlines()
    tables: list[dict] = []
    tokens = MD.parse(text)
    for i, tok in enumerate(tokens):
        if tok.type == "table_open":
            tables.append({"header": 0, "counts": [], "lines": [], "texts": [], "cells": []})
        elif tok.type == "tr_open":
            line = lines[tok.map[0]]
            tables[-1]["counts"].append(source_cells(line))
            tables[-1]["lines"].append(line)
            tables[-1]["texts"].append([])
            tables[-1]["cells"].append([])
        elif tok.type == "th_open":
            tables[-1]["header"] += 1
        elif tok.type == "inline" and tokens[i - 1].type in ("th_open", "td_open"):
            html = MD.renderer.renderInline(tok.children or [], MD.options, {})
            tables[-1]["texts"][-1].append(tok.content)
            tables[-1]["cells"][-1].append(html)
    return tables


def assert_rows_fit(text: str) -> list[dict]:
    """Every row of every table has the header's cell count; no pipe the two GFM
    parsers split differently. Returns the tables."""
    tables = parsed_tables(text)
    for t in tables:
        bad = [line for line, n in zip(t["lines"], t["counts"], strict=True) if n != t["header"]]
        assert not bad, f"{len(bad)} rows without {t['header']} cells, first: {bad[0]}"
        ambiguous = [line for line in t["lines"] if EVEN_ESCAPE_PIPE.search(line)]
        assert not ambiguous, f"a pipe after an even run of backslashes: {ambiguous[0]}"
    return tables


GENERATED = sorted(
    [
        RESULTS / "REPORT.md",
        RESULTS / "ROBUSTNESS.md",
        *RESULTS.glob("BENCH*.md"),
        *RESULTS.glob("sweeps/*/SWEEP.md"),
        *RESULTS.glob("swap_constructions/SWAP.md"),
        ROOT / "README.md",
    ]
)


@pytest.mark.parametrize("path", GENERATED, ids=lambda p: str(p.relative_to(ROOT)))
def test_committed_tables_render_with_every_row_whole(path):
    if not path.is_file():
        pytest.skip(f"{path.name} not generated")
    tables = assert_rows_fit(path.read_text(encoding="utf-8"))
    assert tables, f"{path.name} has tables (the parser found none)"
    assert all(len(t["counts"]) >= 2 for t in tables)  # header and at least one row


def test_report_cells_with_pipes_keep_their_column():
    """The claims of REPORT.md whose criterion has ``|q1|``-like bars: the verdict column
    still holds the verdict (it held the criterion's tail before the escaping)."""
    path = RESULTS / "REPORT.md"
    if not path.is_file():
        pytest.skip("no committed report")
    claims = [t for t in parsed_tables(path.read_text()) if t["cells"][0][5] == "verdict"]
    rows = [r for t in claims for r in t["cells"][1:]]
    barred = [r for r in rows if re.search(r"\|[a-z]+\d*\|", r[3])]
    assert barred, "the report has criteria with |x| bars"
    assert all(re.fullmatch(r"<strong>.*</strong>", r[5]) for r in rows)


HOSTILE = [
    "a|b",
    "|",
    "`a|b`",
    "max |q1| ≤ 10 deg",
    "a\\|b",  # already escaped: stays one pipe
    "a\\\\|b",  # an escaped backslash, then a pipe
    "\\",
    "x\\",
    "**bold | text**",
    "[link|x](a.png)",
    "",
    "a\nb",
]


def test_hostile_cells_render_as_outside_a_table():
    header = ["h|1", "`h|2`", "h3"]
    rows = [[c, f"`{c}`" if "`" not in c and "\\" not in c else c, 7] for c in HOSTILE]
    (t,) = assert_rows_fit(table(header, rows))
    assert len(t["cells"]) == len(rows) + 1
    for cell, source in zip(t["cells"], [header, *rows], strict=True):
        expected = [MD.renderInline(str(s).replace("\n", " ")).strip() for s in source]
        assert cell == expected


def test_code_span_pipe_is_escaped_inside_the_span():
    text = table(["q"], [["`max |q|`"]])
    assert text.splitlines()[2] == r"| `max \|q\|` |"
    (t,) = parsed_tables(text)
    assert t["cells"][1] == ["<code>max |q|</code>"]


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.lists(st.text(alphabet="a|\\` \n*", max_size=8), min_size=3, max_size=3),
        min_size=1,
        max_size=4,
    )
)
def test_any_cells_keep_the_shape(rows):
    tables = assert_rows_fit(table(["a", "b", "c"], rows))
    assert len(tables) == 1 and len(tables[0]["counts"]) == len(rows) + 1
    for row in rows:
        for cell in row:
            once = escape_cell(cell)
            assert escape_cell(once) == once  # idempotent: an escaped pipe stays escaped
            assert "\n" not in once


def test_alignment_and_plain_rule():
    text = table(["a", "b", "c"], [[1, 2, 3]], align=["l", "r", "c"])
    assert text.splitlines()[1] == "|:---|---:|:---:|"
    assert table(["a", "b"], [[1, 2]]).splitlines()[1] == "|---|---|"
    tokens = MD.parse(text)
    styles = [t.attrs.get("style") for t in tokens if t.type == "th_open"]
    assert styles == ["text-align:left", "text-align:right", "text-align:center"]
    assert table(["a", "b"], [["", "x"]]) == "| a | b |\n|---|---|\n|  | x |\n"


@pytest.mark.parametrize(
    ("header", "rows", "align", "what"),
    [
        (["a", "b"], [[1]], None, "row 0"),
        (["a", "b"], [[1, 2], [1, 2, 3]], None, "row 1"),
        (["a", "b"], [[1, 2]], ["l"], "align"),
        (["a", "b"], [[1, 2]], ["l", "x"], "align"),
        ([], [], None, "header"),
    ],
)
def test_impossible_tables_are_refused(header, rows, align, what):
    with pytest.raises(TableError) as err:
        table(header, rows, align)
    assert isinstance(err.value, AnalyzerError) and err.value.what == what
    assert what in str(err.value)
