"""What a finished (or stopped) run produced: :class:`RunResult`."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from analyzer.simulation.envelope import DIVERGED


@dataclass(frozen=True)
class RunResult:
    """What a finished (or stopped) run produced.

    Attributes:
        name: the case name.
        out_dir: the run folder (None for a run in memory).
        mcap: the log file (None when no log was written).
        steps: steps recorded.
        failed_steps: steps flagged as failed.
        wall_time_s: wall time of the loop in s.
        log_time_s: part of it spent writing the log, in s.
        stopped_early: ``on_failure = "stop"``, a divergence or a signal ended the run.
        run: the recorded run (:class:`analyzer.log.RunData`).
        metrics: the run's metrics (``metrics.json``), when computed.
        figures: the PNG files written.
        stop_reason: why the run ended before its end ("" when it did not;
            ``"diverged"`` when its state left the envelope, :attr:`divergence` says how).
        divergence: the reason of a divergence ("" when the run did not diverge).
    """

    name: str
    out_dir: Path | None
    mcap: Path | None
    steps: int
    failed_steps: int
    wall_time_s: float
    log_time_s: float
    stopped_early: bool
    run: Any = None
    metrics: Mapping[str, Any] | None = None
    figures: tuple[Path, ...] = ()
    stop_reason: str = ""
    divergence: str = ""

    @property
    def diverged(self) -> bool:
        """The run's state left its envelope (:mod:`analyzer.simulation.envelope`)."""
        return self.stop_reason == DIVERGED

    @property
    def steps_per_s(self) -> float:
        """Simulated steps per wall-clock second."""
        return self.steps / self.wall_time_s if self.wall_time_s > 0 else float("nan")
