"""Reports of runs: PNG figures, side-by-side tables and the end-of-run summary."""

from analyzer.report.figures import write_figures
from analyzer.report.tables import compare_table, format_metrics_summary

__all__ = ["compare_table", "format_metrics_summary", "write_figures"]
