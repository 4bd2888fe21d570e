"""The papers' claims on the shipped cases (run at 500 Hz to stay fast), checked against
Pinocchio and the `mcap` reader rather than the analyzer's own bookkeeping."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from mcap.reader import make_reader

from analyzer.case import parse_case
from analyzer.simulation import run_case

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow  # the shipped cases at full length (at 500 Hz)


def run(name: str, tmp_path: Path, dt: float = 0.002):
    path = ROOT / "cases" / f"{name}.toml"
    raw = tomllib.loads(path.read_text())
    raw["dt"] = dt
    return run_case(parse_case(raw, path), tmp_path, progress=False, figures=False)


def states(mcap: Path) -> tuple[np.ndarray, np.ndarray]:
    t, q = [], []
    with open(mcap, "rb") as f:
        for _s, _c, msg in make_reader(f).iter_messages(topics=["/analyzer/state"]):
            m = json.loads(msg.data)
            t.append(m["t"])
            q.append(m["q"])
    return np.array(t), np.array(q)


@pytest.fixture(scope="module")
def planar(tmp_path_factory):
    out = tmp_path_factory.mktemp("planar")
    return {v: run(f"planar_insertion_{v}", out) for v in ("abrupt", "idv")}


def test_lee_fig4_closest_reachable_point(planar):
    """Lee 2012 Fig. 4: the 2nd-link point ends at the point of the circle centred at the
    final EE position, radius l3, that is closest to its (unreachable) target."""
    model = pin.buildModelFromUrdf(str(ROOT / "robots" / "planar3.urdf"))
    data = model.createData()
    target = np.array([1.0, 0.2])  # cases/planar_insertion_*.toml, task link2
    for res in planar.values():
        _, q = states(res.mcap)
        pin.framesForwardKinematics(model, data, q[-1])
        ee = data.oMf[model.getFrameId("ee")].translation[:2]
        p2 = data.oMf[model.getFrameId("link2_tip")].translation[:2]
        l3 = np.linalg.norm(ee - p2)
        assert l3 == pytest.approx(0.5, abs=1e-12)
        closest = ee + l3 * (target - ee) / np.linalg.norm(target - ee)
        assert np.linalg.norm(p2 - closest) < 1e-6
        assert np.linalg.norm(ee - [0.3, 1.1]) < 1e-6, "the EE task is kept"


def test_lee_fig2_3_jump_at_abrupt_insertion_only(planar):
    ratio = {v: r.metrics["continuity"]["jump_ratio"] for v, r in planar.items()}
    assert ratio["abrupt"] > 50
    assert ratio["idv"] < 3


@pytest.fixture(scope="module")
def elbow(tmp_path_factory):
    out = tmp_path_factory.mktemp("elbow")
    return {v: run(f"elbow_joint_limit_{v}", out) for v in ("abrupt", "idv")}


def test_lee_fig8_9_elbow_limit(elbow):
    """Lee 2012 Fig. 8-9: abrupt insertion at the buffer border chatters, IDV does not and
    keeps the elbow within its limit (-1.6 rad)."""
    for variant, res in elbow.items():
        t, q = states(res.mcap)
        q4 = q[:, 3]
        enters = t[np.argmax(q4 < -1.4)]
        assert 3.5 < enters < 5.0, f"{variant}: the elbow enters the buffer shortly before 5 s"
        assert q4.min() > -1.6
    crossings = {
        v: next(
            c["measured"] for c in r.metrics["paper_claims"] if c["quantity"] == "border_crossings"
        )
        for v, r in elbow.items()
    }
    assert crossings["idv"] <= 1 < 3 <= crossings["abrupt"]
    assert elbow["idv"].metrics["continuity"]["jump_ratio"] < 3
    assert elbow["abrupt"].metrics["continuity"]["jump_ratio"] > 50
