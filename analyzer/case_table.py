"""A typed reader of case-file tables that knows its key path and file.

Every getter raises :class:`~analyzer.errors.CaseError` naming the file, the key path
(``tasks[1].target``), what was expected and the offending value. Used by the case loader
(:mod:`analyzer.case`), the task parsers (:mod:`analyzer.tasks`) and the targets.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analyzer.errors import CaseError, did_you_mean

REQUIRED: Any = object()
"""Default marker of :class:`CaseTable` getters: the key is required."""


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def as_number(value: Any, key: str, file: Path | str | None) -> float:
    """``value`` as a float, or CaseError(file, key, "a finite number", value)."""
    if not _is_number(value):
        raise CaseError(file, key, "a finite number", value)
    return float(value)


def as_vector(
    value: Any, key: str, file: Path | str | None, length: int | None = None
) -> np.ndarray:
    """``value`` (a list of finite numbers, of ``length`` if given) as a float array.

    Raises:
        CaseError: not a list of finite numbers, or of the wrong length.
    """
    what = "a list of finite numbers" if length is None else f"a list of {length} numbers"
    if not isinstance(value, list | tuple) or not all(_is_number(x) for x in value):
        raise CaseError(file, key, what, value)
    if length is not None and len(value) != length:
        raise CaseError(file, key, what, value)
    if not value:
        raise CaseError(file, key, "a non-empty list of finite numbers", value)
    return np.array(value, dtype=float)


@dataclass(frozen=True)
class CaseTable:
    """A view on one table of a case file that knows its key path and file.

    Every getter raises :class:`~analyzer.errors.CaseError` naming ``path.key``, what was
    expected and the offending value.

    Attributes:
        data: the raw table (from ``tomllib``).
        path: key path of the table inside the case, e.g. ``tasks[1]``.
        file: the case file, or None for an in-memory case.
    """

    data: Mapping[str, Any]
    path: str
    file: Path | str | None = None

    def key(self, name: str) -> str:
        """Key path of entry ``name``: ``tasks[1].target``."""
        return f"{self.path}.{name}" if self.path else name

    def error(self, name: str, expected: str, value: Any = None) -> CaseError:
        """A CaseError about entry ``name`` of this table."""
        return CaseError(self.file, self.key(name), expected, value)

    def has(self, name: str) -> bool:
        """True when the table has entry ``name``."""
        return name in self.data

    def check_keys(self, allowed: Iterable[str]) -> None:
        """Raise on the first key (sorted) that is not in ``allowed``."""
        allowed = sorted(set(allowed))
        for name in sorted(self.data):
            if name not in allowed:
                hint = did_you_mean(name, allowed)
                hint = f"; {hint}" if hint else ""
                raise self.error(name, f"one of the keys {allowed} (unknown key{hint})", name)

    def get(self, name: str, default: Any = REQUIRED) -> Any:
        """The raw entry ``name``; CaseError if it is missing and has no default."""
        if name in self.data:
            return self.data[name]
        if default is REQUIRED:
            raise self.error(name, "a value (required key is missing)")
        return default

    def number(
        self,
        name: str,
        default: Any = REQUIRED,
        *,
        positive: bool = False,
        nonnegative: bool = False,
    ) -> float:
        """Entry ``name`` as a float (optionally > 0 or >= 0)."""
        if name not in self.data and default is not REQUIRED:
            return default
        value = as_number(self.get(name), self.key(name), self.file)
        if positive and not value > 0:
            raise self.error(name, "a positive number", value)
        if nonnegative and not value >= 0:
            raise self.error(name, "a number >= 0", value)
        return value

    def vector(self, name: str, length: int | None = None, default: Any = REQUIRED) -> np.ndarray:
        """Entry ``name`` as a float array (of ``length`` if given)."""
        if name not in self.data and default is not REQUIRED:
            return default
        return as_vector(self.get(name), self.key(name), self.file, length)

    def string(
        self, name: str, choices: Iterable[str] | None = None, default: Any = REQUIRED
    ) -> str:
        """Entry ``name`` as a string (one of ``choices`` if given)."""
        value = self.get(name, default)
        if not isinstance(value, str) or not value:
            raise self.error(name, "a non-empty string", value)
        if choices is not None and value not in choices:
            hint = did_you_mean(value, choices)
            raise self.error(name, f"one of {sorted(choices)}{f' ({hint})' if hint else ''}", value)
        return value

    def table(self, name: str) -> CaseTable:
        """Entry ``name`` as a sub-table (required)."""
        value = self.get(name)
        if not isinstance(value, Mapping):
            raise self.error(name, "a table", value)
        return CaseTable(value, self.key(name), self.file)
