"""What a run records about itself: the resolved case (``analyzer.case``) and the
environment it ran in (``analyzer.environment``: versions, machine, provenance)."""

from __future__ import annotations

from typing import Any

from analyzer.simulation.native_output import QPOASES_NOTICE


def case_metadata(case: Any, joint_names: Any = ()) -> dict[str, Any]:
    """The resolved case as logged in the ``analyzer.case`` metadata record (with the
    model's ``joint_names``, in the order of q, for the figures and readers)."""
    meta = dict(case.raw)
    meta["joint_names"] = list(joint_names)
    meta["robot"] = str(case.robot)
    meta["case_file"] = "" if case.file is None else str(case.file)
    meta["transition"] = case.transition
    meta["integrator"] = case.integrator
    meta["on_failure"] = case.on_failure
    meta["schedule"] = [
        {
            "t": e.t,
            "duration": e.duration,
            "stack": [list(lv) for lv in e.stack],
            "profile": e.profile,
        }
        for e in case.schedule
    ]
    return meta


_ENVIRONMENT: dict[str, str] = {}


def run_environment(case: Any) -> dict[str, str]:
    """The ``analyzer.environment`` record of a run: versions and machine (computed once
    per process) and the provenance of the case's run (:func:`analyzer.provenance.
    provenance`: analyzer version, git commit, solver and its options, compiler flags)."""
    from analyzer.provenance import provenance

    if not _ENVIRONMENT:
        from analyzer.log.writer import environment_info

        _ENVIRONMENT.update({str(k): str(v) for k, v in environment_info().items()})
        _ENVIRONMENT["qpoases"] = QPOASES_NOTICE
    options = dict(case.controller_options)
    return {**_ENVIRONMENT, **provenance(options.get("solver"), options.get("solver_options"))}
