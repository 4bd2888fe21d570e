"""Running a case: setup -> closed loop -> columnar record -> log, metrics and figures.

Rooms of the run, in the order data flows:

* :mod:`analyzer.simulation.setup`: case -> model, tasks, controller, schedule, compiled task
  Function (:func:`prepare`);
* :mod:`analyzer.simulation.open_loop`: open-loop walks of a schedule for export and benches
  (the HQP controller's compiled step is :mod:`analyzer.controllers.hqp.compiled_step`);
* :mod:`analyzer.simulation.loop`: the closed loop (:func:`~analyzer.simulation.loop.simulate`);
* :mod:`analyzer.simulation.integrators`: one control period of the plant;
* :mod:`analyzer.simulation.record`: the columnar record the loop fills and the log, the metrics
  and the figures read.

:func:`run_prepared` and :func:`run_case` run a case into ``out_root/<name>/``
(``run.mcap``, ``metrics.json``, figures; a run with contacts also its Foxglove
``layout.json``, :mod:`analyzer.log.layout`) or, with ``out_root=None``, in memory.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from analyzer.case import Case
from analyzer.errors import RunInterrupted
from analyzer.fileio import atomic_write_text, naming_file
from analyzer.log.layout import write_run_layout
from analyzer.log.lock import run_folder_lock
from analyzer.simulation.loop import simulate
from analyzer.simulation.metadata import case_metadata
from analyzer.simulation.result import RunResult
from analyzer.simulation.setup import Setup, prepare


def run_metrics(run: Any) -> dict[str, Any]:
    """Metrics of a run, from its record alone (used by ``run`` and ``report``).

    :func:`analyzer.metrics.compute_metrics` plus the case's identity, the machine, and
    the paper claims of the case (:mod:`analyzer.claims`).
    """
    from analyzer.claims import measure_claims
    from analyzer.metrics import compute_metrics

    metrics = compute_metrics(run)
    case = run.case
    paper = case.get("paper") or {}
    metrics["case"] = {
        key: case.get(key, "")
        for key in ("name", "description", "controller", "transition", "level", "robot")
    }
    metrics["case"]["robot"] = Path(str(case.get("robot", ""))).name
    metrics["case"]["paper_source"] = paper.get("source", "")
    metrics["environment"] = dict(run.environment)
    metrics["paper_claims"] = measure_claims(run, metrics)
    return metrics


def _finish(result: RunResult, out_dir: Path | None, figures: bool) -> RunResult:
    """Metrics (and, for a run folder, metrics.json, figures and a run with contacts'
    Foxglove layout) of a finished run."""
    with np.errstate(all="ignore"):  # metrics of a diverged run: numbers, not warnings
        metrics = run_metrics(result.run)
    metrics["wall_time_s"] = result.wall_time_s
    metrics["log_time_s"] = result.log_time_s
    metrics["stopped_early"] = result.stopped_early
    metrics["complete"] = result.run.complete
    metrics["stop_reason"] = result.stop_reason
    metrics["divergence"] = result.divergence
    figs: tuple[Path, ...] = ()
    if out_dir is not None:
        atomic_write_text(
            out_dir / "metrics.json", json.dumps(metrics, indent=2, sort_keys=True) + "\n"
        )
        write_run_layout(out_dir, list(result.run.contacts))  # runs with contacts only
        if figures and result.run.steps:
            from analyzer.report import write_figures

            figs = tuple(write_figures(result.run, out_dir))
    return replace(result, metrics=metrics, figures=figs)


def run_prepared(
    setup: Setup,
    out_root: Path | None,
    *,
    progress: bool = True,
    figures: bool = True,
    live: Any = None,
) -> RunResult:
    """Simulate a prepared case into ``out_root/<name>/`` (MCAP, metrics.json, figures),
    or in memory when ``out_root`` is None (nothing written). ``live``: an
    :class:`analyzer.log.LiveView` serving the logged run (with ``out_root`` only).

    Raises:
        RunInterrupted: SIGINT/SIGTERM; the log and ``metrics.json`` (``"complete":
            false``) of the part that ran are written first, its result is attached.
    """
    if out_root is None:
        try:
            return _finish(simulate(setup, None, progress=progress), None, figures)
        except RunInterrupted as stop:
            stop.result = _finish(stop.result, None, figures)
            raise
    out_dir = Path(out_root) / setup.case.name
    with run_folder_lock(out_dir):  # one writer per run folder (a second run exits 2)
        try:
            result = simulate_logged(setup, out_dir / "run.mcap", progress=progress, live=live)
        except RunInterrupted as stop:
            stop.result = _finish(stop.result, out_dir, figures=False)
            raise
        return _finish(result, out_dir, figures)


def simulate_logged(
    setup: Setup, mcap: Path, *, progress: bool = True, live: Any = None
) -> RunResult:
    """Run the loop of a prepared case and log it into ``mcap`` (metrics not computed),
    and to ``live`` (an :class:`analyzer.log.LiveView`) when given.

    The MCAP file is finished (indexed) even if the loop raises or is interrupted.

    Raises:
        RunInterrupted: SIGINT/SIGTERM, with the result of the part that ran attached.
    """
    from analyzer.log import RunLogger
    from analyzer.log.foxglove import obstacle_entity
    from analyzer.simulation.metadata import run_environment

    case, model = setup.case, setup.model
    extra = [t.obstacle_geometry() for t in setup.tasks.values() if hasattr(t, "obstacle_geometry")]
    logger = RunLogger(
        Path(mcap),
        case=case_metadata(case, model.joint_names),
        environment=run_environment(case),
        urdf_path=case.robot,
        link_names=model.link_names,
        link_poses=setup.link_poses,
        visuals=model.visuals,
        extra_entities=[obstacle_entity(g) for g in extra],
        contact_frames={name: setup.tasks[name].frame for name in setup.contacts},
        tf_rate_hz=case.tf_rate_hz,
        live=live,
    )
    try:
        with naming_file(mcap), logger as log:
            result = simulate(setup, log, progress=progress)
    except RunInterrupted as stop:
        stop.result = _logged(stop.result, logger)
        raise
    return _logged(result, logger)


def _logged(result: RunResult, logger: Any) -> RunResult:
    """``result`` with the logger's total time (finishing the file included)."""
    return replace(result, log_time_s=float(logger.log_time_s))


def run_case(
    case: Case,
    out_root: Path | None,
    *,
    codegen: bool = True,
    progress: bool = True,
    figures: bool = True,
) -> RunResult:
    """Prepare and run one case (see :func:`run_prepared`)."""
    return run_prepared(
        prepare(case, codegen=codegen), out_root, progress=progress, figures=figures
    )


__all__ = [
    "RunInterrupted",
    "RunResult",
    "Setup",
    "prepare",
    "run_case",
    "run_metrics",
    "run_prepared",
    "simulate",
    "simulate_logged",
]
