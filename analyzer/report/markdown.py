"""The one writer of Markdown tables (GitHub Flavored Markdown, GFM).

Every generated table (``REPORT.md``, ``SWEEP.md``, ``ROBUSTNESS.md``, ``BENCH*.md``, the
README's task reference) goes through :func:`table`, so a cell renders in a table the way
its Markdown renders outside one:

- a cell is Markdown source (``**bold**``, code spans and links stay as they are);
- every ``|`` that is not already escaped gets a backslash, also inside code spans: a GFM
  table splits its rows on the pipes *before* it parses code spans, and removes the
  backslash of ``\\|`` afterwards, so the code span of ``max |q|`` is written with
  ``max \\|q\\|`` between its backticks.
  A pipe counts as escaped when an odd number of backslashes precede it (``\\|``; in
  ``\\\\|`` the backslash is itself escaped and the pipe would split the row), which is
  where cmark-gfm (GitHub) and markdown-it agree; escaping is idempotent. One thing GFM
  cannot show: a backslash right before a pipe inside a code span;
- a line ending in a cell becomes a space (a GFM row is one line; outside a table a line
  ending inside a paragraph renders as a space too).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence

from analyzer.errors import AnalyzerError

ALIGN_RULES = {"l": ":---", "r": "---:", "c": ":---:"}
"""Delimiter cell of each column alignment; a column without one is ``---``."""
_PLAIN_RULE = "---"
_UNESCAPED_PIPE = re.compile(r"(\\*)\|")
_LINE_END = re.compile(r"\r\n|\r|\n")


class TableError(AnalyzerError, ValueError):
    """A Markdown table asked for with an impossible shape or alignment.

    Attributes:
        what: the offending part (``row 3``, ``align``).
        expected: what it should have been.
        value: what it was.
    """

    def __init__(self, what: str, expected: str, value: object) -> None:
        self.what, self.expected, self.value = what, expected, value
        super().__init__(f"Markdown table: {what}: expected {expected}, got {value!r}")


def escape_cell(value: object) -> str:
    """``str(value)`` as one GFM table cell: pipes escaped, line endings made spaces,
    surrounding whitespace stripped (GFM strips it too)."""
    text = _LINE_END.sub(" ", str(value)).strip()

    def escaped(match: re.Match[str]) -> str:
        slashes = match.group(1)
        return match.group(0) if len(slashes) % 2 else f"{slashes}\\|"

    return _UNESCAPED_PIPE.sub(escaped, text)


def _row(cells: Sequence[str]) -> str:
    """``| a | b |`` (an empty cell is two spaces between its pipes)."""
    return "| " + " | ".join(cells) + " |"


def table(
    header: Sequence[str],
    rows: Iterable[Sequence[object]],
    align: Sequence[str] | None = None,
) -> str:
    """A GFM table, one line per row, ending with a newline.

    Args:
        header: the column titles (Markdown, escaped like the cells).
        rows: the rows, each with one value per column; values are ``str()``'d.
        align: per column ``"l"``, ``"r"`` or ``"c"`` (left, right, centred); None: no
            alignment (``---``) in every column.

    Raises:
        TableError: a row or ``align`` has not one entry per column, an alignment is not
            ``l``/``r``/``c``, or the header is empty.
    """
    n = len(header)
    if n == 0:
        raise TableError("header", "at least one column", list(header))
    if align is None:
        rule = [_PLAIN_RULE] * n
    else:
        if len(align) != n:
            raise TableError("align", f"{n} entries (one per column)", list(align))
        bad = [a for a in align if a not in ALIGN_RULES]
        if bad:
            raise TableError("align", "entries 'l', 'r' or 'c'", bad[0])
        rule = [ALIGN_RULES[a] for a in align]
    lines = [_row([escape_cell(h) for h in header]), "|" + "|".join(rule) + "|"]
    for i, row in enumerate(rows):
        cells = [escape_cell(c) for c in row]
        if len(cells) != n:
            raise TableError(f"row {i}", f"{n} cells (one per column)", list(row))
        lines.append(_row(cells))
    return "\n".join(lines) + "\n"
