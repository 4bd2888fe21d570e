"""Controller registry: a plain dict from the case's ``controller`` key to a class path.

Classes are imported lazily so that a controller with heavy dependencies costs nothing
until a case selects it. Add a controller by writing one module here and one line below.
"""

from __future__ import annotations

import importlib

from analyzer.controllers.base import Controller, StepInput, StepResult, TaskRows

CONTROLLERS: dict[str, str] = {
    "null_space": "analyzer.controllers.null_space:NullSpaceController",
    "linear": "analyzer.controllers.linear:LinearBlendController",
    "idv": "analyzer.controllers.idv:IDVController",
    "continuous_inverse": "analyzer.controllers.continuous_inverse:ContinuousInverseController",
    "hqp": "analyzer.controllers.hqp:HQPController",
}


def controller_class(name: str) -> type:
    """Return the controller class registered under ``name``.

    Raises:
        KeyError: ``name`` is not a key of :data:`CONTROLLERS`.
    """
    module, _, attr = CONTROLLERS[name].partition(":")
    return getattr(importlib.import_module(module), attr)


__all__ = ["CONTROLLERS", "Controller", "StepInput", "StepResult", "TaskRows", "controller_class"]
