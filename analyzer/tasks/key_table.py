"""The task reference: every task type with its keys, rendered from the registry.

``analyzer tasks`` prints :func:`render_text`; ``analyzer tasks --markdown`` prints
:func:`render_markdown`, which is the README's "Task reference" table between the
:data:`README_START` and :data:`README_END` markers (a test keeps them equal). Both read
the key declarations of :mod:`analyzer.tasks.keys` that the table readers use.
"""

from __future__ import annotations

from analyzer.report.markdown import table
from analyzer.report.tables import text_table
from analyzer.tasks import TASK_TYPES
from analyzer.tasks.keys import COMMON_KEYS, LEVELS, TaskKey

COMMON = "(every type)"
"""Row label of the keys every task table accepts."""
HEADER = ("task type", "key", "type", "default", "unit", "levels", "meaning")
README_START = "<!-- task-reference:start (generated: analyzer tasks --markdown) -->"
README_END = "<!-- task-reference:end -->"


def levels_text(levels: tuple[str, ...]) -> str:
    """``all`` for every control level, else the levels comma-separated."""
    return "all" if tuple(levels) == LEVELS else ", ".join(levels)


def type_summary(kind: str) -> str:
    """First line of the docstring of the task class registered as ``kind``."""
    doc = TASK_TYPES[kind].__doc__ or ""
    line = doc.strip().splitlines()[0] if doc.strip() else ""
    return line.replace("``", "")


def reference_groups() -> list[tuple[str, tuple[TaskKey, ...]]]:
    """(label, keys): the common keys, then each registered type with its own keys.

    A type's keys are its ``activation`` key (which activations its signal can drive)
    and its declared ``keys``, in declaration order.
    """
    groups: list[tuple[str, tuple[TaskKey, ...]]] = [(COMMON, COMMON_KEYS)]
    for kind, cls in TASK_TYPES.items():
        groups.append((kind, [k for k in cls.table_keys() if k not in COMMON_KEYS]))
    return groups


def _cells(key: TaskKey) -> list[str]:
    return [key.name, key.type, key.default_text, key.unit, levels_text(key.levels), key.meaning]


def render_markdown() -> str:
    """The reference as one Markdown table (one row per key, grouped by type)."""
    rows = [
        [("" if i else f"`{label}`" if label != COMMON else label), *_cells(key)]
        for label, keys in reference_groups()
        for i, key in enumerate(keys)
    ]
    return table(HEADER, rows)


def render_text() -> str:
    """The reference as plain text: one aligned table of keys per task type."""
    blocks = []
    for label, keys in reference_groups():
        title = label if label == COMMON else f"{label}: {type_summary(label)}"
        blocks.append(f"{title}\n" + text_table(HEADER[1:], [_cells(k) for k in keys], "  "))
    return "\n".join(blocks)
