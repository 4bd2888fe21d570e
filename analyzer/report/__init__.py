"""Reports of runs: PNG figures, side-by-side tables and the end-of-run summary; the one
Markdown table writer (:mod:`analyzer.report.markdown`) and ``REPORT.md``
(:mod:`analyzer.report.reproduction`; its contact-transition families:
:mod:`analyzer.report.contacts`).

:func:`write_figures` is imported on first use (PEP 562 module ``__getattr__``): it
brings in matplotlib (≈ 0.8 s), which a run with ``--no-figures`` never needs.
"""

from typing import Any

from analyzer.report.tables import compare_table, format_metrics_summary

__all__ = ["compare_table", "format_metrics_summary", "write_figures"]


def __getattr__(name: str) -> Any:
    if name == "write_figures":
        from analyzer.report.figures import write_figures

        return write_figures
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
