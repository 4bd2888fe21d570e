"""Sweep specifications: sweep files, ``--set`` values, the grid and its validation.

A sweep file (TOML; shipped ones in ``sweeps/`` at the repo root)::

    case = "planar_insertion_idv"      # a case name in cases/ or a path (relative to this file)
    name = "insertion_duration"        # optional, default the case name
    [grid]
    "schedule.1.duration" = [0.1, 0.5]
    "controller,transition" = [["idv", "idv"], ["hqp", "hqp"]]   # zipped keys

Each grid key is a dotted key of :meth:`analyzer.case.Case.with_values`. A key made of
several dotted keys joined by commas is *zipped*: its values are lists with one value per
key, varied together (a controller and the transition it supports). The grid is the
Cartesian product over the grid keys, in file order then ``--set`` order, the last key
varying fastest.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from analyzer.case import REPO_ROOT, Case, load_case, resolve_case_path
from analyzer.errors import CaseError

SWEEPS_DIR = REPO_ROOT / "sweeps"
_SWEEP_KEYS = {"case", "name", "grid", "description"}
_BARE_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_.+-]*")


@dataclass(frozen=True)
class Combination:
    """One run of a sweep: its stable id and the values applied to the case.

    Attributes:
        run: id stable under ``--resume`` (a hash of the values, prefixed by the grid index).
        values: dotted key -> value, in grid key order.
    """

    run: str
    values: Mapping[str, Any]


@dataclass(frozen=True)
class SweepSpec:
    """A sweep: the base case, the sweep's name and its grid.

    Attributes:
        case: the base case (validated).
        name: the sweep name (output folder ``DIR/<name>``).
        grid: grid key (one dotted key, or several joined by commas) -> values.
        file: the sweep file, or None when the sweep is a case plus ``--set``.
    """

    case: Case
    name: str
    grid: Mapping[str, tuple[Any, ...]]
    file: Path | None = None

    @property
    def keys(self) -> tuple[str, ...]:
        """The dotted keys of the grid, zipped keys split, in grid order (the CSV columns)."""
        return tuple(k for gk in self.grid for k in split_key(gk))


def split_key(grid_key: str) -> tuple[str, ...]:
    """The dotted keys of a grid key (``"controller,transition"`` -> two keys)."""
    return tuple(k.strip() for k in grid_key.split(","))


def parse_values(text: str, key: str, file: str | Path | None = None) -> tuple[Any, ...]:
    """``--set`` values: TOML literals separated by top-level commas; a bare word is a string.

    ``0.1,0.2`` -> (0.1, 0.2); ``idv,hqp`` -> ("idv", "hqp"); ``[1, 2],[3, 4]`` -> two lists.

    Raises:
        CaseError: an empty list or an item that is neither a TOML literal nor a bare word.
    """
    items, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append(text[start:i])
            start = i + 1
    items.append(text[start:])
    values = []
    for item in (s.strip() for s in items):
        try:
            values.append(tomllib.loads(f"v = {item}")["v"])
        except tomllib.TOMLDecodeError:
            if not _BARE_WORD.fullmatch(item):
                raise CaseError(
                    file, key, "values as TOML literals or bare words separated by commas", item
                ) from None
            values.append(item)
    return tuple(values)


def parse_set(option: str) -> tuple[str, tuple[Any, ...]]:
    """One ``--set KEY=V1,V2,...`` option as (grid key, values).

    Raises:
        CaseError: no ``=`` or no key.
    """
    key, sep, text = option.partition("=")
    if not sep or not key.strip():
        raise CaseError(None, "--set", "KEY=V1,V2,... (a dotted case key)", option)
    return key.strip(), parse_values(text, key.strip())


def resolve_sweep_path(name_or_path: str | Path) -> Path | None:
    """A sweep file path (``*.toml`` with a ``case`` key), or a name in ``sweeps/``; else None."""
    p = Path(name_or_path)
    for candidate in (p, SWEEPS_DIR / p, SWEEPS_DIR / f"{p}.toml"):
        if candidate.is_file() and candidate.suffix == ".toml":
            try:
                raw = tomllib.loads(candidate.read_text(encoding="utf-8"))
            except (tomllib.TOMLDecodeError, UnicodeDecodeError):
                return None
            if "case" in raw:
                return candidate
    return None


def load_spec(
    case_or_sweep: str | Path,
    sets: Sequence[tuple[str, Sequence[Any]]] = (),
    *,
    name: str | None = None,
) -> SweepSpec:
    """A sweep from a case (name or path) or a sweep file, with ``--set`` keys added or overriding.

    Args:
        case_or_sweep: a sweep file (path or name in ``sweeps/``) or a case (name or path).
        sets: (grid key, values) pairs from ``--set``, applied after the file's grid.
        name: override of the sweep name.

    Raises:
        CaseError: a bad sweep file (naming the file and key), an unknown case, an empty grid.
    """
    grid: dict[str, tuple[Any, ...]] = {}
    sweep_file = resolve_sweep_path(case_or_sweep)
    sweep_name = None
    if sweep_file is not None:
        raw = tomllib.loads(sweep_file.read_text(encoding="utf-8"))
        for key in sorted(set(raw) - _SWEEP_KEYS):
            raise CaseError(sweep_file, key, f"one of the keys {sorted(_SWEEP_KEYS)}", key)
        if not isinstance(raw["case"], str):
            raise CaseError(sweep_file, "case", "a case name or path (string)", raw["case"])
        case_ref = sweep_file.parent / raw["case"]
        case = load_case(case_ref if case_ref.is_file() else raw["case"])
        if not isinstance(raw["grid"], dict):
            raise CaseError(sweep_file, "grid", 'a table of "KEY" = [values]', raw["grid"])
        for key, values in raw["grid"].items():
            if not isinstance(values, list) or not values:
                raise CaseError(sweep_file, f"grid.{key}", "a non-empty array of values", values)
            grid[key] = tuple(values)
        sweep_name = raw.get("name")
        if sweep_name is not None and not isinstance(sweep_name, str):
            raise CaseError(sweep_file, "name", "a string", sweep_name)
    else:
        case = load_case(resolve_case_path(case_or_sweep))
    for key, values in sets:
        grid[key] = tuple(values)
    if not grid:
        raise CaseError(
            sweep_file or case.file, "grid", "at least one swept key (--set KEY=V1,V2 or [grid])"
        )
    final = name or sweep_name or case.name
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", final) or final in {".", ".."}:
        raise CaseError(sweep_file, "name", "a folder-safe name (letters, digits, _ . -)", final)
    spec = SweepSpec(case=case, name=final, grid=grid, file=sweep_file)
    _check_zipped(spec)
    return spec


def _check_zipped(spec: SweepSpec) -> None:
    seen: set[str] = set()
    for grid_key, values in spec.grid.items():
        keys = split_key(grid_key)
        for k in keys:
            if not k or k in seen:
                raise CaseError(spec.file, f"grid.{grid_key}", "each dotted key once", k)
            seen.add(k)
        if len(keys) > 1:
            for v in values:
                if not isinstance(v, list) or len(v) != len(keys):
                    raise CaseError(
                        spec.file,
                        f"grid.{grid_key}",
                        f"each value a list of {len(keys)} values (one per key, zipped)",
                        v,
                    )


def run_id(index: int, values: Mapping[str, Any]) -> str:
    """A folder-safe run id: grid index and a hash of the values (stable under --resume)."""
    text = json.dumps(dict(values), sort_keys=True, default=str)
    return f"{index:04d}-{hashlib.sha256(text.encode()).hexdigest()[:8]}"


def expand(spec: SweepSpec) -> tuple[Combination, ...]:
    """Every combination of the grid (Cartesian product; zipped keys vary together)."""
    keys = [split_key(k) for k in spec.grid]
    out = []
    for index, choice in enumerate(itertools.product(*spec.grid.values())):
        values: dict[str, Any] = {}
        for ks, v in zip(keys, choice, strict=True):
            values.update(zip(ks, v, strict=True) if len(ks) > 1 else {ks[0]: v})
        out.append(Combination(run_id(index, values), values))
    return tuple(out)


def describe(values: Mapping[str, Any]) -> str:
    """``dt=0.001, controller=idv``: a combination on one line."""
    return ", ".join(f"{k}={_literal(v)}" for k, v in values.items())


def _literal(v: Any) -> str:
    return v if isinstance(v, str) else json.dumps(v)


def case_key_paths(case: Case, key: str) -> tuple[str, ...]:
    """The key paths a case error names for ``key`` (``tasks.ee.gain`` -> ``tasks[0].gain``)."""
    parts = key.split(".")
    if parts[0] == "tasks" and len(parts) > 2:
        names = [t.get("name") for t in case.raw.get("tasks", [])]
        if parts[1] in names:
            return (".".join([f"tasks[{names.index(parts[1])}]", *parts[2:]]),)
    if parts[0] == "schedule" and len(parts) > 2:
        n = len(case.raw.get("schedule", []))
        idx = range(1, n) if parts[1] == "*" else [int(parts[1])] if parts[1].isdigit() else []
        return tuple(".".join([f"schedule[{i}]", *parts[2:]]) for i in idx)
    return (key,)


def guilty_key(case: Case, values: Mapping[str, Any], error: CaseError) -> str | None:
    """The swept key a case error is about (its key path starts with it), or None."""
    for key in values:
        for path in case_key_paths(case, key):
            if error.key == path or error.key.startswith((path + ".", path + "[")):
                return key
        if error.key == key:
            return key
    return None


def apply(spec: SweepSpec, combo: Combination) -> Case:
    """The base case with the combination's values applied (validated by the case reader)."""
    return spec.case.with_values(combo.values)
