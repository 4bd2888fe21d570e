"""The fallback command of a failed step (analyzer.simulation.fallback) and its effect on a
torque-level run whose solver fails (injected failures)."""

from __future__ import annotations

import numpy as np
import pytest

from analyzer.case import load_case
from analyzer.controllers import CONTROLLERS, StepResult
from analyzer.controllers.hqp import HQPController
from analyzer.simulation import prepare, run_prepared
from analyzer.simulation.fallback import BRAKE_RATE, fallback_command


def test_brake_stops_the_joints_at_every_level():
    rng = np.random.default_rng(0)
    dq = rng.normal(size=4)
    M = rng.normal(size=(4, 4))
    M = M @ M.T + 4 * np.eye(4)
    h = rng.normal(size=4)
    u, cmd = fallback_command("brake", "velocity", dq, np.ones(4), None, None)
    assert np.array_equal(u, np.zeros(4)) and np.array_equal(cmd, u)
    u, cmd = fallback_command("brake", "acceleration", dq, np.ones(4), None, None)
    assert np.allclose(u, -BRAKE_RATE * dq) and np.array_equal(cmd, u)
    u, cmd = fallback_command("brake", "torque", dq, np.ones(4), M, h)
    assert np.allclose(cmd, h - BRAKE_RATE * M @ dq)  # tau = h - k_b M dq
    assert np.allclose(np.linalg.solve(M, cmd - h), u)


def test_hold_keeps_the_last_command():
    rng = np.random.default_rng(1)
    M = np.diag([2.0, 3.0])
    h = rng.normal(size=2)
    last = np.array([0.5, -0.25])
    u, cmd = fallback_command("hold", "torque", np.ones(2), last, M, h)
    assert np.array_equal(cmd, last) and np.allclose(M @ u + h, last)


class FlakyHQP(HQPController):
    """Test double: the HQP controller whose step fails at every step of a window."""

    def __init__(self, *args, fail_start=0.5, fail_stop=1.5, **kwargs):
        super().__init__(*args, **kwargs)
        self.window = (fail_start, fail_stop)

    def step(self, inp):
        result = super().step(inp)
        if self.window[0] <= inp.t < self.window[1]:
            return StepResult(np.full(self.nq, np.nan), found=False, status="injected failure")
        return result


@pytest.fixture
def flaky(monkeypatch):
    monkeypatch.setitem(CONTROLLERS, "flaky_hqp", f"{__name__}:FlakyHQP")


def _flaky_run(on_failure: str):
    case = load_case("joint_limit_hqp").with_values(
        {"controller": "flaky_hqp", "on_failure": on_failure, "duration": 2.0, "dt": 0.001}
    )
    return run_prepared(prepare(case, codegen=False), None, progress=False, figures=False)


def test_injected_failures_at_the_torque_level_stay_bounded_with_the_brake(flaky):
    res = _flaky_run("brake")
    d = res.run
    failed = ~d.found
    assert failed.sum() == 1000 and not res.diverged
    # during the failures the joint speeds decay (q̈ = -k_b q̇), they never grow
    speed = np.abs(d.dq[failed]).max(axis=1)
    assert np.all(np.diff(speed) <= 1e-12)
    assert speed[-1] < 1e-3 * max(speed[0], 1e-9) + 1e-9
    # the arm ends near where the failures began: at most |dq| / k_b further
    k0 = int(np.flatnonzero(failed)[0])
    drift = np.abs(d.q[failed][-1] - d.q[k0])
    assert np.all(drift <= np.abs(d.dq[k0]) / BRAKE_RATE + 1e-6)


def test_holding_the_last_torque_drives_the_arm_away(flaky):
    """The reason for the brake: the same failures with ``hold`` move the arm much further."""
    brake, hold = _flaky_run("brake"), _flaky_run("hold")
    failed = ~brake.run.found
    k0 = int(np.flatnonzero(failed)[0])
    moved = {
        name: np.abs(r.run.q[: k0 + 1000] - r.run.q[k0]).max()
        for name, r in (("brake", brake), ("hold", hold))
    }
    assert moved["hold"] > 10 * moved["brake"]
