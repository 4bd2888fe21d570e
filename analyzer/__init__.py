"""Analyzer of continuous task transitions in prioritized robot control.

The Python API (:mod:`analyzer.api`)::

    import analyzer
    case = analyzer.load_case("planar_insertion_idv")
    run = analyzer.run(case)                # in memory; out=DIR writes DIR/<name>/
    analyzer.read_run("results/planar_insertion_idv/run.mcap")

The API names are imported on first use, so ``import analyzer`` stays light.
"""

from typing import Any

from analyzer.errors import AnalyzerError, CaseError, ModelError, RunInterrupted, SolverError

__version__ = "0.1.0"

_API = ("Run", "SolverSeries", "load_case", "read_run", "run")


def __getattr__(name: str) -> Any:
    if name in _API:
        from analyzer import api

        return getattr(api, name)
    raise AttributeError(f"module 'analyzer' has no attribute {name!r}")


__all__ = [
    "AnalyzerError",
    "CaseError",
    "ModelError",
    "Run",
    "RunInterrupted",
    "SolverError",
    "SolverSeries",
    "__version__",
    "load_case",
    "read_run",
    "run",
]
