"""Fixtures shared by several test modules."""

from __future__ import annotations

import dataclasses

import pytest

from analyzer.controllers.hqp.solvers import SOLVERS


@pytest.fixture
def recovering_cold_start(monkeypatch):
    """qpOASES whose cold retry lifts a user's ``nWSR = 1``: with that option every first
    attempt fails and every retry succeeds, which exercises the retry path on any case."""
    spec = SOLVERS["qpoases"]
    cold = {**spec.cold_start, "nWSR": 1000}
    monkeypatch.setitem(SOLVERS, "qpoases", dataclasses.replace(spec, cold_start=cold))
