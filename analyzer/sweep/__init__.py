"""Parameter sweeps of a case: ``analyzer sweep`` on a process pool or a Dask cluster.

* :mod:`analyzer.sweep.spec`: sweep files, ``--set`` values, the grid, run ids;
* :mod:`analyzer.sweep.engines`: the worker function and the pool / Dask engines;
* :mod:`analyzer.sweep.table`: rows, flattened metrics, atomic ``sweep.csv``/``sweep.json``;
* :mod:`analyzer.sweep.derived`: the ``sweep.*`` columns (largest in-window jump, ...);
* :mod:`analyzer.sweep.report`: ``SWEEP.md`` and the figures;
* :mod:`analyzer.sweep.runner`: :func:`run_sweep`, the order of work and interrupts.
"""

from __future__ import annotations

from analyzer.sweep.runner import SweepResult, run_sweep
from analyzer.sweep.spec import Combination, SweepSpec, expand, load_spec, parse_set

__all__ = [
    "Combination",
    "SweepResult",
    "SweepSpec",
    "expand",
    "load_spec",
    "parse_set",
    "run_sweep",
]
