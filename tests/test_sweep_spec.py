"""Sweep specs without running anything: Case.with_values, --set values, the grid, run ids."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from analyzer.case import load_case, parse_case
from analyzer.errors import CaseError
from analyzer.simulation import case_metadata
from analyzer.sweep.spec import (
    case_key_paths,
    describe,
    expand,
    guilty_key,
    load_spec,
    parse_set,
    parse_values,
    resolve_sweep_path,
)

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def planar():
    return load_case("planar_insertion_idv")


def test_with_values_sets_every_kind_of_key(planar):
    case = planar.with_values(
        {
            "dt": 0.001,
            "duration": 6.0,
            "tasks.ee.gain": 10.0,
            "tasks.link2.target": [0.9, 0.3],
            "schedule.1.duration": 0.25,
            "controller_options.foo": 1,
            "initial.q": [0.2, 0.5, 0.5],
        }
    )
    assert (case.dt, case.duration, case.steps) == (0.001, 6.0, 6000)
    assert case.tasks[0]["gain"] == 10.0 and case.tasks[1]["target"] == [0.9, 0.3]
    assert case.schedule[1].duration == 0.25
    assert dict(case.controller_options) == {"foo": 1}
    assert case.initial_q == (0.2, 0.5, 0.5)
    assert (case.name, case.file, case.robot) == (planar.name, planar.file, planar.robot)
    # the original is untouched (deep copy of the raw table)
    assert planar.tasks[0]["gain"] == 5.0 and planar.dt == 0.0005
    assert planar.schedule[1].duration == 0.5 and "controller_options" not in planar.raw
    # the applied values are what the log's analyzer.case metadata holds
    meta = case_metadata(case)
    assert meta["dt"] == 0.001 and meta["tasks"][0]["gain"] == 10.0
    assert meta["schedule"][1]["duration"] == 0.25


def test_with_values_equals_the_edited_case_file(planar, tmp_path):
    """A value applied by with_values reads exactly like the same value written in the file."""
    text = planar.file.read_text().replace("dt = 0.0005", "dt = 0.001")
    text = text.replace("duration = 0.5", "duration = 0.2")
    edited = parse_case(tomllib.loads(text), planar.file)
    swept = planar.with_values({"dt": 0.001, "schedule.1.duration": 0.2})
    assert swept == edited


def test_schedule_star_sets_every_entry_after_the_first():
    case = load_case("swap_three_tasks_hqp")
    n = len(case.schedule)
    assert n >= 3
    swept = case.with_values({"schedule.*.duration": 0.3})
    assert swept.schedule[0] == case.schedule[0]
    assert all(e.duration == 0.3 for e in swept.schedule[1:])


def test_nested_task_key(planar):
    case = load_case("joint_limit_hqp").with_values({"tasks.jl1.activation.buffer": 0.05})
    assert case.tasks[0]["activation"] == {"type": "joint_limit_buffer", "buffer": 0.05}


@pytest.mark.parametrize(
    ("values", "key", "hint"),
    [
        ({"dtt": 0.001}, "dtt", "closest: dt"),
        ({"tasks.eee.gain": 1.0}, "tasks.eee.gain", "closest: ee"),
        ({"tasks.ee": 1.0}, "tasks.ee", "tasks.<task name>.<key>"),
        ({"schedule.5.duration": 1.0}, "schedule.5.duration", "0 to 1"),
        ({"schedule.x.duration": 1.0}, "schedule.x.duration", "schedule.<i>.<key>"),
        ({"dt.sub": 1.0}, "dt.sub", "to be a table"),
    ],
)
def test_unknown_keys_name_the_key_and_the_closest_names(planar, values, key, hint):
    with pytest.raises(CaseError) as info:
        planar.with_values(values)
    assert info.value.key == key and hint in str(info.value)
    assert str(planar.file) in str(info.value)


@pytest.mark.parametrize(
    ("values", "key"),
    [
        ({"dt": -0.001}, "dt"),
        ({"dt": "fast"}, "dt"),
        ({"schedule.1.duration": -1.0}, "schedule[1].duration"),
        ({"schedule.1.t": 20.0}, "schedule[1].t"),
        ({"level": "position"}, "level"),
    ],
)
def test_bad_values_raise_through_the_case_reader(planar, values, key):
    with pytest.raises(CaseError) as info:
        planar.with_values(values)
    assert info.value.key == key
    (swept,) = values
    assert guilty_key(planar, values, info.value) == swept


def test_case_key_paths(planar):
    assert case_key_paths(planar, "tasks.link2.gain") == ("tasks[1].gain",)
    assert case_key_paths(planar, "schedule.*.duration") == ("schedule[1].duration",)
    assert case_key_paths(planar, "dt") == ("dt",)


def test_parse_values_toml_literals_and_bare_words():
    assert parse_values("0.1,0.2,1e-3", "dt") == (0.1, 0.2, 0.001)
    assert parse_values("idv, hqp", "transition") == ("idv", "hqp")
    assert parse_values('[1, 2],[3.5, 4], "a,b", true', "k") == ([1, 2], [3.5, 4], "a,b", True)
    assert parse_values("{ a = 1, b = [2, 3] }", "k") == ({"a": 1, "b": [2, 3]},)
    assert parse_set("schedule.1.duration=0.1,0.5") == ("schedule.1.duration", (0.1, 0.5))
    for bad in ("1 2", "", "[1,"):
        with pytest.raises(CaseError):
            parse_values(bad, "k")
    with pytest.raises(CaseError):
        parse_set("dt")


def test_grid_is_the_cartesian_product_with_zipped_keys():
    spec = load_spec(
        "planar_insertion_idv",
        [
            ("dt", (0.002, 0.001)),
            ("controller,transition", (["idv", "idv"], ["hqp", "hqp"], ["linear", "linear"])),
        ],
    )
    assert spec.keys == ("dt", "controller", "transition")
    combos = expand(spec)
    assert len(combos) == 6
    assert [dict(c.values) for c in combos[:3]] == [
        {"dt": 0.002, "controller": "idv", "transition": "idv"},
        {"dt": 0.002, "controller": "hqp", "transition": "hqp"},
        {"dt": 0.002, "controller": "linear", "transition": "linear"},
    ]
    assert len({c.run for c in combos}) == 6
    # ids depend on the values only: the same sweep gives the same ids
    assert [c.run for c in expand(load_spec("planar_insertion_idv", list(spec.grid.items())))] == [
        c.run for c in combos
    ]
    assert describe(combos[0].values) == "dt=0.002, controller=idv, transition=idv"


def test_zipped_values_must_match_the_keys():
    with pytest.raises(CaseError, match="list of 2 values"):
        load_spec("planar_insertion_idv", [("controller,transition", ("idv",))])
    with pytest.raises(CaseError, match="each dotted key once"):
        load_spec("planar_insertion_idv", [("dt,dt", ([0.1, 0.1],))])


def test_sweep_file_and_set_override(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(
        f'case = "{ROOT / "cases" / "planar_insertion_idv.toml"}"\nname = "mine"\n'
        '[grid]\n"dt" = [0.002, 0.001]\n"schedule.1.duration" = [0.1]\n'
    )
    assert resolve_sweep_path(f) == f
    assert resolve_sweep_path(ROOT / "cases" / "planar_insertion_idv.toml") is None
    spec = load_spec(f, [("dt", (0.004,)), ("tasks.ee.gain", (1.0, 2.0))])
    assert spec.name == "mine" and spec.file == f
    assert dict(spec.grid) == {
        "dt": (0.004,),
        "schedule.1.duration": (0.1,),
        "tasks.ee.gain": (1.0, 2.0),
    }
    f.write_text('case = "planar_insertion_idv"\ncolour = 1\n[grid]\ndt = [0.1]\n')
    with pytest.raises(CaseError) as info:
        load_spec(f)
    assert info.value.key == "colour" and str(f) in str(info.value)
    f.write_text('case = "planar_insertion_idv"\n[grid]\ndt = []\n')
    with pytest.raises(CaseError, match=r"grid\.dt"):
        load_spec(f)
    with pytest.raises(CaseError, match="at least one swept key"):
        load_spec("planar_insertion_idv")


def test_shipped_sweeps_expand_and_their_cases_exist():
    files = sorted((ROOT / "sweeps").glob("*.toml"))
    assert len(files) >= 3
    for f in files:
        spec = load_spec(f)
        combos = expand(spec)
        assert len(combos) >= 4
        for c in combos:
            spec.case.with_values(c.values)  # every combination reads as a case


def test_contact_sweep_reads_its_own_base_case_with_room_for_every_duration():
    """The base case comes from sweeps/cases/ (a path relative to the sweep file), is no sweep
    itself, and every removal (two phases of the entry's duration for force_ramp and hqp,
    one event for abrupt) ends at least 1 s before the run does."""
    from analyzer.metrics.continuity import schedule_events

    spec = load_spec("contact_transition_duration")
    base = ROOT / "sweeps" / "cases" / "solo12_release_foot.toml"
    assert spec.case.file.resolve() == base and spec.case.name == base.stem
    assert resolve_sweep_path(base) is None and not (ROOT / "cases" / base.name).exists()
    combos = expand(spec)
    assert len(combos) == 12
    for combo in combos:
        case = spec.case.with_values(combo.values)
        d = combo.values["schedule.1.duration"]
        events = schedule_events(case.raw, case.file)
        phases = 1 if combo.values["transition"] == "abrupt" else 2
        assert [e.t for e in events] == pytest.approx([2.0 + i * d for i in range(phases)])
        assert max(e.end for e in events) <= case.raw["duration"] - 1.0 + 1e-9
