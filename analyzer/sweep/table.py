"""The sweep table: one row per run, flattened metrics, atomic ``sweep.csv`` / ``sweep.json``.

Row columns, in order: ``run``, one column per swept key (named exactly as the key),
``status`` (:data:`STATUSES`: ``ok`` | ``failed_steps`` | ``diverged`` | ``error``, see
:func:`run_status`), ``error`` (what went wrong, "" for ``ok``), ``run_dir`` (relative to
the sweep folder), then
every scalar of the run's ``metrics.json`` flattened with dots (lists are left out: the
per-event values are in the run's own file), then the sweep's derived columns
(:mod:`analyzer.sweep.derived`, prefixed ``sweep.``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

FIXED_COLUMNS = ("run",)
STATUS_COLUMNS = ("status", "error", "run_dir")
STATUSES = ("ok", "failed_steps", "diverged", "error")
"""Row statuses: a run that finished with every step solved; one that finished with failed
steps (the fallback command applied, ``failed_steps.count`` > 0); one whose state left its
envelope (:mod:`analyzer.simulation.envelope`, stopped there); one that raised or was
stopped by a signal."""
FINISHED = STATUSES[:3]
"""Statuses of rows that hold a deterministic result (``resume`` keeps them)."""
TIMING_PREFIXES = ("timing.", "wall_time_s", "log_time_s", "environment.")
"""Columns that depend on the machine and the moment, not on the run's numbers."""


def flatten(metrics: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Every scalar (number, string, bool, None) of nested ``metrics``, keys joined by dots."""
    out: dict[str, Any] = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        elif value is None or isinstance(value, str | int | float | bool):
            out[name] = value
    return out


def run_status(metrics: Mapping[str, Any]) -> tuple[str, str]:
    """The status (:data:`STATUSES`, never ``error``) and the error text of a finished run,
    from its ``metrics.json``: a divergence first, then failed steps, else ``ok``."""
    if metrics.get("stop_reason") == "diverged":
        return "diverged", str(metrics.get("divergence", ""))
    failed = int((metrics.get("failed_steps") or {}).get("count", 0))
    if failed:
        return "failed_steps", f"{failed} failed steps (fallback on_failure applied)"
    return "ok", ""


def is_timing(column: str) -> bool:
    """True for a column that varies from one execution to the next (times, machine)."""
    return column.startswith(TIMING_PREFIXES) or column == "sweep.median_step_time_s"


def columns(keys: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The table's columns: fixed ones, the swept keys, status, then every metric (sorted)."""
    head = [*FIXED_COLUMNS, *keys, *STATUS_COLUMNS]
    rest = sorted({c for r in rows for c in r} - set(head))
    return head + rest


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, str):
        return value
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return json.dumps(value)


def csv_text(keys: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> str:
    """The CSV of ``rows`` (lists and bools as JSON, None as an empty cell)."""
    cols = columns(keys, rows)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(cols)
    for r in rows:
        writer.writerow([_cell(r.get(c)) for c in cols])
    return buf.getvalue()


def write_atomic(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file and ``os.replace`` (never half-written)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_table(
    sweep_dir: Path, header: Mapping[str, Any], keys: Sequence[str], rows: Sequence[Mapping]
) -> tuple[Path, Path]:
    """Write ``sweep.json`` (header + columns + rows) then ``sweep.csv``, each atomically."""
    doc = {**header, "columns": columns(keys, rows), "rows": [dict(r) for r in rows]}
    j = write_atomic(sweep_dir / "sweep.json", json.dumps(doc, indent=1, sort_keys=False) + "\n")
    c = write_atomic(sweep_dir / "sweep.csv", csv_text(keys, rows))
    return c, j


def read_rows(sweep_dir: Path) -> dict[str, dict[str, Any]]:
    """The rows of an earlier ``sweep.json`` by run id ({} when missing or unreadable)."""
    path = sweep_dir / "sweep.json"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return {}
    rows = doc.get("rows") if isinstance(doc, dict) else None
    if not isinstance(rows, list):
        return {}
    return {str(r["run"]): r for r in rows if isinstance(r, dict) and "run" in r}
