"""Run logs: ``run.mcap`` for Foxglove (writer, reader, schemas, scene/tf, live view).

Topics, schemas and metadata names are in :mod:`analyzer.log.schemas`; the Foxglove
layout that shows them is ``analyzer/data/layout.json``, and a run with contacts writes
its own (:mod:`analyzer.log.layout`: the static one plus its contacts' normal forces).
"""

from analyzer.log.live import LiveView
from analyzer.log.reader import LoggedEvent, RunData, TaskSeries, read_run
from analyzer.log.schemas import TOPICS
from analyzer.log.writer import RunLogger, environment_info

__all__ = [
    "TOPICS",
    "LiveView",
    "LoggedEvent",
    "RunData",
    "RunLogger",
    "TaskSeries",
    "environment_info",
    "read_run",
]
