"""Analyzer of continuous task transitions in prioritized robot control."""

from analyzer.errors import AnalyzerError, CaseError, ModelError, SolverError

__version__ = "0.1.0"

__all__ = ["AnalyzerError", "CaseError", "ModelError", "SolverError", "__version__"]
