"""One exception hierarchy for the whole analyzer.

Every error carries the data that explains it (file, key path, value, expectation) as
attributes, and a message that names them, so the CLI can print it on one line.
"""

from __future__ import annotations

import difflib
import signal
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

MAX_SUGGESTIONS = 3  # closest matches named in an "unknown name" message
SUGGESTION_CUTOFF = 0.5  # difflib similarity ratio in [0, 1] below which a name is not offered
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""The signals that stop a run cleanly (:class:`RunInterrupted`) instead of killing it."""


def plain(value: Any) -> Any:
    """``value`` with numpy scalars and arrays turned into plain Python numbers and lists.

    Error messages print values with ``repr``; ``[np.float64(0.0), ...]`` (numpy >= 2)
    reads worse than ``[0.0, ...]``. Lists, tuples and dicts are converted recursively;
    anything else is returned unchanged.
    """
    if hasattr(value, "tolist") and callable(value.tolist):  # numpy scalar or array
        return plain(value.tolist())
    if isinstance(value, list | tuple):
        return type(value)(plain(v) for v in value)
    if isinstance(value, Mapping):
        return {k: plain(v) for k, v in value.items()}
    return value


def closest_names(name: str, known: Iterable[str]) -> list[str]:
    """Up to :data:`MAX_SUGGESTIONS` names of ``known`` closest to ``name`` (difflib).

    Compared case-insensitively, best first; empty when nothing is similar enough.
    """
    known = list(known)
    lowered = {k.lower(): k for k in known}
    matches = difflib.get_close_matches(
        str(name).lower(), list(lowered), n=MAX_SUGGESTIONS, cutoff=SUGGESTION_CUTOFF
    )
    return [lowered[m] for m in matches]


def did_you_mean(name: str, known: Iterable[str]) -> str:
    """``"did you mean 'ee'?"`` (or ``"'a' or 'b'"``) for an unknown ``name``; ``""`` if
    no known name is close."""
    matches = closest_names(name, known)
    if not matches:
        return ""
    return "did you mean " + " or ".join(repr(m) for m in matches) + "?"


class AnalyzerError(Exception):
    """Base class of every error the analyzer raises on purpose."""


class CaseError(AnalyzerError):
    """A case file is invalid.

    Attributes:
        file: the case file (or None for an in-memory case).
        key: the key path inside the case, e.g. ``tasks[1].target``.
        expected: what was expected there.
        value: the offending value (``None`` when the key is missing).
    """

    def __init__(self, file: str | Path | None, key: str, expected: str, value: Any = None) -> None:
        self.file = None if file is None else str(file)
        self.key = key
        self.expected = expected
        self.value = value
        where = f"{self.file}: " if self.file else ""
        got = "" if value is None else f", got {plain(value)!r}"
        super().__init__(f"{where}{key}: expected {expected}{got}")


class ModelError(AnalyzerError):
    """A robot model (URDF) is invalid or a frame/joint name is unknown.

    Attributes:
        file: the URDF file (or None).
        element: the offending element, e.g. ``joint 'j3'`` or ``frame 'tool'``.
        expected: what was expected.
    """

    def __init__(self, file: str | Path | None, element: str, expected: str) -> None:
        self.file = None if file is None else str(file)
        self.element = element
        self.expected = expected
        where = f"{self.file}: " if self.file else ""
        super().__init__(f"{where}{element}: expected {expected}")


class SolverError(AnalyzerError):
    """A QP or linear-algebra solve failed in a way the caller asked to treat as fatal.

    Attributes:
        solver: the solver plugin name (e.g. ``qpoases``).
        status: the solver's own return status.
        level: the cascade level (0 = highest) where it happened, if known.
    """

    def __init__(self, solver: str, status: str, level: int | None = None) -> None:
        self.solver = solver
        self.status = status
        self.level = level
        at = "" if level is None else f" at level {level}"
        super().__init__(f"solver {solver!r} failed{at}: {status}")


class RunInterrupted(AnalyzerError):  # noqa: N818 (a requested stop, not a failure)
    """A run stopped by a signal (SIGINT, SIGTERM) after recording its last finished step.

    The log of the part that ran is finished (indexed) and, for a run folder, its
    ``metrics.json`` written with ``"complete": false`` before this is raised.

    Attributes:
        signum: the signal number.
        t: simulated time in s of the last recorded step.
        result: the :class:`analyzer.simulation.RunResult` of the part that ran (set by the runner).
        outcome: what the stop leaves written (the CLI prints it after the message).
    """

    outcome = (
        'the log and metrics.json of the steps that ran are written (metrics "complete": false)'
    )

    def __init__(self, signum: int, t: float, result: object = None) -> None:
        self.signum, self.t, self.result = int(signum), float(t), result
        super().__init__(f"stopped by {signal.Signals(signum).name} at t = {t:g} s")

    @property
    def exit_code(self) -> int:
        """128 + the signal number (130 for SIGINT, 143 for SIGTERM), as a shell reports it."""
        return 128 + self.signum


class BatchInterrupted(RunInterrupted):
    """A command of several runs stopped by a signal before every run was done.

    Each run in progress finished its step and wrote its log and ``metrics.json``
    (``"complete": false``); the runs not started did not start.

    Attributes:
        command: the command stopped (``reproduce``, ``sweep``).
        stopped: label of each run stopped mid-way -> the simulated time (s) of its last step.
        not_run: labels of the runs that did not start.
        t: the latest of the ``stopped`` times (0 when no run was in progress).
    """

    not_run_title = "not run"
    """How the message names the runs of :attr:`not_run`."""

    def __init__(
        self, command: str, signum: int, stopped: Mapping[str, float], not_run: Sequence[str]
    ) -> None:
        super().__init__(signum, max(stopped.values(), default=0.0))
        self.command = command
        self.stopped, self.not_run = dict(stopped), tuple(not_run)
        self.args = (f"{command} stopped by {signal.Signals(signum).name}: {self.runs()}",)

    def runs(self) -> str:
        """``stopped after their current step: a (t = 1.5 s); not run: b, c``."""
        runs = ", ".join(f"{label} (t = {t:g} s)" for label, t in self.stopped.items())
        return (
            f"stopped after their current step: {runs or 'none'}; "
            f"{self.not_run_title}: {', '.join(self.not_run) or 'none'}"
        )


class ReproductionInterrupted(BatchInterrupted):
    """``analyzer reproduce`` stopped by a signal before every run was done.

    Each run in progress finished its step and wrote its log and ``metrics.json``
    (``"complete": false``), the runs not started did not start, and ``REPORT.md`` and
    ``reproduce.json`` were not written (a reader keeps the previous ones). Labels are
    ``name`` or ``name (dt/2)``.
    """

    outcome = (
        'the run.mcap and metrics.json ("complete": false) of each stopped case are written; '
        "REPORT.md and reproduce.json are not (the previous report, if any, is kept)"
    )

    def __init__(self, signum: int, stopped: Mapping[str, float], not_run: Sequence[str]) -> None:
        super().__init__("reproduce", signum, stopped, not_run)


class SweepInterrupted(BatchInterrupted):
    """``analyzer sweep`` stopped by a signal before every run was done.

    On a process pool or with ``--jobs 1``: each run in progress finished its step, wrote
    its ``metrics.json`` (``"complete": false``, and ``run.mcap`` unless ``--no-logs``) and
    is an ``error`` row naming the signal; the runs not started did not start and have no
    row. On a Dask cluster (``engine = "dask"``) the futures not finished were cancelled
    (:attr:`not_run`): Dask does not interrupt a run a worker has already started, which
    ends there without a row. The table holds every row that ran; ``SWEEP.md`` and the
    figures were not rewritten. Labels are run ids.

    Attributes:
        table: the ``sweep.csv`` written.
        rows: the number of rows in it.
        engine: ``"pool"`` (process pool or ``--jobs 1``) or ``"dask"``.
    """

    def __init__(
        self,
        signum: int,
        stopped: Mapping[str, float],
        not_run: Sequence[str],
        *,
        table: str | Path,
        rows: int,
        engine: str = "pool",
    ) -> None:
        self.table, self.rows, self.engine = Path(table), int(rows), engine
        if engine == "dask":
            self.not_run_title = "cancelled on the Dask cluster"
        super().__init__("sweep", signum, stopped, not_run)
        self.outcome = self._outcome()

    def _outcome(self) -> str:
        """What the stop left written (printed by the CLI after the message)."""
        kept = (
            f"{self.table} holds every row that ran ({self.rows}); SWEEP.md and the figures "
            "are not rewritten"
        )
        if self.engine == "dask":
            return (
                "a run a Dask worker had already started is not interrupted (it runs to its "
                f"end there, without a row); {kept}; --resume runs the cancelled runs"
            )
        return (
            'each stopped run wrote its metrics.json ("complete": false; and run.mcap unless '
            f"--no-logs) and is an error row; {kept}; --resume runs the stopped and not-run runs"
        )
