"""Fingerprints of runs: what must not move when the code around the numbers changes.

A fingerprint holds, for one run, the command, the joint positions and every task's error
at ``samples`` evenly spaced steps, and every metric of ``metrics.json`` that is not a
time measurement (flattened with dots). :func:`compare` lists the entries of two
fingerprints that differ by more than ``rtol`` relative to ``max(1, |a|, |b|)``.

``tests/data/fingerprints.json`` holds the fingerprints of every shipped case, made with
``python scripts/fingerprint.py``; ``tests/test_fingerprints.py`` runs every case and
compares. A change that moves a shipped number on purpose regenerates the file and says
why in its commit.

:func:`case_fingerprint` fingerprints a case's run in memory (:func:`analyzer.api.run`):
the same loop as ``analyzer run``, without the log, and the same metrics, computed from
the same record (a logged run's metrics are computed from its record too, never from
the file read back); :func:`case_fingerprints` does so for several cases in a process
pool. The arrays of a run read back from its MCAP are those of its record (floats
written with their shortest round-trip repr; a non-finite number of the record is
written as null and read back as NaN, so the two would differ only for ±inf).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from analyzer.case import Case, load_case

SAMPLES = 100
# metric keys that hold wall-clock measurements or the machine, never compared
TIMING_KEYS = ("timing", "time_s", "wall", "environment", "provenance")
# metrics of another run (the refinement at dt/2 that `analyzer reproduce` adds)
SECOND_RUN = "continuity.refinement"


def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts/lists -> ``{"a.b[0].c": leaf}``."""
    out: dict[str, Any] = {}
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            out.update(flatten(v, f"{prefix}[{i}]"))
    else:
        out[prefix] = obj
    return out


def _is_timing(key: str) -> bool:
    return any(word in key for word in TIMING_KEYS)


def _comparable_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """Flattened metrics without time measurements and without ``paper_claims``.

    Claims are interpretations declared in the case files (their wording, quantities and
    criteria change with the report); what they measure are functions of the recorded
    arrays, which the fingerprint samples, and of the other metrics, which it compares.
    ``continuity.refinement`` holds numbers of a second run (at dt/2), not of this one.
    """
    flat = flatten({k: v for k, v in metrics.items() if k != "paper_claims"})
    return {k: v for k, v in flat.items() if not _is_timing(k) and not k.startswith(SECOND_RUN)}


def fingerprint(run: Any, metrics: Mapping[str, Any], samples: int = SAMPLES) -> dict[str, Any]:
    """The fingerprint of a run (a :class:`analyzer.log.RunData`-like record) and its metrics.

    Args:
        run: has ``t``, ``q``, ``command`` (K rows) and ``tasks`` (name -> ``.error``).
        metrics: the run's metrics (``metrics.json``).
        samples: number of sampled steps.
    """
    k = int(np.asarray(run.t).shape[0])
    idx = np.unique(np.linspace(0, max(k - 1, 0), samples).round().astype(int)) if k else []
    idx = np.asarray(idx, dtype=int)
    return {
        "steps": k,
        "sampled_steps": idx.tolist(),
        "command": np.asarray(run.command)[idx].tolist(),
        "q": np.asarray(run.q)[idx].tolist(),
        "task_errors": {n: np.asarray(s.error)[idx].tolist() for n, s in run.tasks.items()},
        "metrics": _comparable_metrics(metrics),
    }


def _close(a: Any, b: Any, rtol: float) -> bool:
    if (
        isinstance(a, bool)
        or isinstance(b, bool)
        or not (isinstance(a, int | float) and isinstance(b, int | float))
    ):
        return a == b
    if not (math.isfinite(a) and math.isfinite(b)):
        return a == b or (math.isnan(a) and math.isnan(b))
    return abs(a - b) <= rtol * max(1.0, abs(a), abs(b))


def compare(
    expected: Mapping[str, Any], actual: Mapping[str, Any], rtol: float = 1e-9
) -> list[str]:
    """The differences between two fingerprints, one line each (empty when they agree).

    Every entry of ``expected`` must be in ``actual`` with the same value; entries only in
    ``actual`` (a metric added later) are not differences.
    """
    a, b = flatten(dict(expected)), flatten(dict(actual))
    diffs = []
    for key in sorted(a):
        if key not in b:
            diffs.append(f"{key}: {a[key]!r} -> <missing>")
        elif not _close(a[key], b[key], rtol):
            diffs.append(f"{key}: {a[key]!r} -> {b[key]!r}")
    return diffs


def case_fingerprint(
    case: Case | str | Path, samples: int = SAMPLES, codegen: bool = True
) -> dict[str, Any]:
    """The fingerprint of a case's run in memory (nothing written).

    Args:
        case: a :class:`~analyzer.case.Case`, a case name in ``cases/`` or a path.
        samples: number of sampled steps.
        codegen: compiled C for the model (default) or interpreted CasADi.
    """
    from analyzer.api import run

    result = run(case, codegen=codegen)
    return fingerprint(result.data, result.metrics, samples)


def case_fingerprints(
    cases: Iterable[Case | str | Path], jobs: int = 2, samples: int = SAMPLES
) -> dict[str, dict[str, Any]]:
    """The fingerprints of ``cases`` (each a :class:`~analyzer.case.Case`, a name or a
    path) run in memory, longest first, in a ``spawn`` pool of ``jobs`` processes
    (:func:`analyzer.workers.spawn_pool`; in this process when ``jobs`` is 1).

    Returns:
        Case name -> fingerprint, in the order of ``cases``.
    """
    from analyzer.workers import spawn_pool

    loaded = [c if isinstance(c, Case) else load_case(c) for c in cases]
    order = sorted(loaded, key=lambda c: -c.steps)
    if jobs <= 1:
        prints = {c.name: case_fingerprint(c, samples) for c in order}
    else:
        with spawn_pool(min(jobs, len(order))) as pool:
            futures = {c.name: pool.submit(case_fingerprint, c, samples) for c in order}
            prints = {name: f.result() for name, f in futures.items()}
    return {c.name: prints[c.name] for c in loaded}
