"""The public Python API: analyzer.load_case / run / read_run and the Run object."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

import analyzer
from analyzer.errors import CaseError


@pytest.fixture(scope="module")
def short_case():
    return replace(analyzer.load_case("planar_insertion_idv"), duration=4.5)


@pytest.fixture(scope="module")
def runs(short_case, tmp_path_factory):
    out = tmp_path_factory.mktemp("api")
    return analyzer.run(short_case), analyzer.run(short_case, out=out, figures=False), out


def test_run_in_memory_has_the_documented_shapes(runs, short_case):
    mem, _, _ = runs
    k, nq = short_case.steps + 1, 3
    assert mem.out_dir is None
    assert mem.t.shape == (k,) and mem.q.shape == mem.dq.shape == mem.command.shape == (k, nq)
    assert mem.tasks["ee"].value.shape == mem.tasks["ee"].target.shape == (k, 2)
    assert mem.tasks["link2"].activation.shape == mem.tasks["link2"].level.shape == (k,)
    assert mem.solver.qp_count.shape == mem.solver.step_time_s.shape == mem.solver.found.shape
    assert mem.metrics["steps"] == k


def test_run_in_memory_equals_the_run_written_by_the_cli_path(runs):
    mem, disk, out = runs
    on_disk = json.loads((out / "planar_insertion_idv" / "metrics.json").read_text())
    assert disk.metrics == on_disk
    np.testing.assert_array_equal(mem.command, disk.command)
    back = analyzer.read_run(out / "planar_insertion_idv" / "run.mcap")
    np.testing.assert_array_equal(back.command, disk.command)
    np.testing.assert_array_equal(back.tasks["ee"].error, mem.tasks["ee"].error)
    for key in ("continuity", "priority_violation", "failed_steps", "paper_claims"):
        assert back.metrics[key] == mem.metrics[key] == on_disk[key]


def test_to_dataframe_has_one_row_per_step(runs):
    mem, _, _ = runs
    df = mem.to_dataframe()
    assert len(df) == mem.t.size and df.index.name == "t"
    joints = mem.data.joint_names
    assert len(joints) == mem.command.shape[1]
    np.testing.assert_array_equal(df[f"command.{joints[2]}"].to_numpy(), mem.command[:, 2])
    for key in ("q", "dq", "command"):
        assert [c for c in df.columns if c.startswith(f"{key}.")] == [f"{key}.{j}" for j in joints]
    assert not any("[" in c for c in df.columns if c.split(".")[0] in ("q", "dq", "command"))
    np.testing.assert_array_equal(df["ee.error[1]"].to_numpy(), mem.tasks["ee"].error[:, 1])


def test_case_errors_raise_case_error():
    with pytest.raises(CaseError, match="no_such_case"):
        analyzer.run("no_such_case")
