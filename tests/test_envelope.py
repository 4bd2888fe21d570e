"""Diverged runs (analyzer.simulation.envelope): stopped, reported once, never 'ok'."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from types import SimpleNamespace

import numpy as np

from analyzer.case import load_case
from analyzer.log import read_run
from analyzer.simulation import prepare, run_prepared
from analyzer.simulation.envelope import Envelope
from analyzer.sweep.table import run_status

MODEL = SimpleNamespace(
    joint_names=("a", "b"),
    lower=np.array([-1.0, -np.inf]),
    upper=np.array([1.0, np.inf]),
    velocity_limit=np.array([2.0, 0.0]),
)


def test_envelope_names_the_joint_and_the_reason():
    env = Envelope.of(MODEL, 0.2, 10.0)
    assert env.violation(np.array([1.19, 1e6]), np.array([19.9, 1e9])) == ""
    assert "joint a at 1.21" in env.violation(np.array([1.21, 0.0]), np.zeros(2))
    assert "joint_margin" in env.violation(np.array([-1.3, 0.0]), np.zeros(2))
    why = env.violation(np.zeros(2), np.array([-20.5, 0.0]))
    assert "joint a moving at -20.5/s" in why and "velocity_factor" in why
    assert env.violation(np.array([0.0, np.nan]), np.zeros(2)) == "non-finite state (joint b)"


DQ0 = [30.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
"""30 rad/s on the Panda's joint 1: 14 x its 2.175 rad/s limit from the first step."""


def _diverging_case():
    return load_case("joint_limit_hqp").with_values(
        {"name": "diverging", "duration": 0.05, "initial.dq": DQ0}
    )


def test_a_diverged_run_stops_with_an_error_event_and_incomplete_metrics(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy warning reaches the user
        res = run_prepared(prepare(_diverging_case()), tmp_path, progress=False, figures=False)
    assert res.diverged and res.stopped_early and res.steps == 1
    assert "joint panda_joint1 moving at" in res.divergence
    metrics = json.loads((tmp_path / "diverging" / "metrics.json").read_text())
    assert metrics["complete"] is False and metrics["stop_reason"] == "diverged"
    assert metrics["divergence"] == res.divergence
    assert run_status(metrics) == ("diverged", res.divergence)
    logged = read_run(tmp_path / "diverging" / "run.mcap")  # readable up to the last good step
    assert logged.steps == 1
    errors = [e for e in logged.events if e.level == "ERROR"]
    assert len(errors) == 1 and "run diverged" in errors[0].message


def test_analyzer_run_exits_1_with_one_line(tmp_path):
    case = tmp_path / "diverging.toml"
    base = load_case("joint_limit_hqp")
    raw = base.file.read_text()
    raw = raw.replace('name = "joint_limit_hqp"', 'name = "diverging"')
    raw = raw.replace("duration = 5.0", "duration = 0.05", 1)
    raw = raw.replace("[initial]\n", f"[initial]\ndq = {DQ0}\n", 1)
    raw = raw.replace('robot = "robots/panda.urdf"', f'robot = "{base.robot}"')
    case.write_text(raw)
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "analyzer.cli",
            "run",
            str(case),
            "--out",
            str(tmp_path),
            "--quiet",
            "--no-figures",
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 1, out.stderr
    lines = [ln for ln in (out.stdout + out.stderr).splitlines() if ln.strip()]
    assert len(lines) == 1 and "DIVERGED" in lines[0] and "panda_joint1" in lines[0]
    assert "Warning" not in out.stderr


def test_run_status_of_finished_runs():
    assert run_status({"failed_steps": {"count": 0}, "stop_reason": ""}) == ("ok", "")
    status, why = run_status({"failed_steps": {"count": 3}, "stop_reason": ""})
    assert status == "failed_steps" and "3 failed steps" in why
    assert run_status(
        {"failed_steps": {"count": 3}, "stop_reason": "diverged", "divergence": "x"}
    ) == ("diverged", "x")
