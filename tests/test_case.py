"""Case files: every shipped case loads; bad input raises CaseError naming file and key."""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from pathlib import Path

import pytest

from analyzer.case import list_cases, load_case, parse_case
from analyzer.errors import CaseError

ROOT = Path(__file__).resolve().parents[1]
PLANAR = ROOT / "cases" / "planar_insertion_idv.toml"


def base_case() -> dict:
    return tomllib.loads(PLANAR.read_text())


def test_every_shipped_case_loads():
    paths = list_cases()
    assert len(paths) >= 13
    names = [load_case(p).name for p in paths]
    assert len(set(names)) == len(names)
    for p in paths:
        assert load_case(p).name == p.stem, "a case's name key matches its file name"


def test_case_by_name_and_defaults():
    case = load_case("planar_insertion_idv")
    assert case.file == PLANAR
    assert case.robot == (ROOT / "robots" / "planar3.urdf").resolve()
    assert case.steps == 20000
    assert case.integrator == "euler" and case.on_failure == "brake"
    assert case.schedule[1].stack == (("ee",), ("link2",))


def test_with_controller_options_merges_and_leaves_the_case_alone():
    case = load_case("singularity_hqp")
    before = dict(case.controller_options)
    assert before.get("solver") == "qpoases"
    swept = case.with_controller_options(solver="daqp", mode="reference")
    assert dict(swept.controller_options) == {**before, "solver": "daqp", "mode": "reference"}
    assert dict(case.controller_options) == before
    assert (swept.name, swept.schedule, swept.file) == (case.name, case.schedule, case.file)


def _expect(raw: dict, key: str, tmp_path: Path) -> CaseError:
    path = tmp_path / "bad.toml"
    with pytest.raises(CaseError) as info:
        parse_case(raw, path)
    err = info.value
    assert err.key == key
    assert str(path) in str(err) and key in str(err)
    return err


@pytest.mark.parametrize(
    ("mutate", "key"),
    [
        (lambda c: c.update(colour="red"), "colour"),
        (lambda c: c.pop("dt"), "dt"),
        (lambda c: c.update(dt=-0.001), "dt"),
        (lambda c: c.update(dt="fast"), "dt"),
        (lambda c: c.update(level="position"), "level"),
        (lambda c: c.update(duration=0.0), "duration"),
        (lambda c: c.update(robot="robots/nope.urdf"), "robot"),
        (lambda c: c["initial"].update(q="zero"), "initial.q"),
        (lambda c: c["initial"].update(dq=[0.0]), "initial.dq"),
        (lambda c: c.pop("initial"), "initial"),
        (lambda c: c["tasks"][1].update(name="ee"), "tasks[1].name"),
        (lambda c: c["schedule"][1].update(stack=[["ee"], ["elbow"]]), "schedule[1].stack[1]"),
        (lambda c: c["schedule"][1].update(stack="ee"), "schedule[1].stack"),
        (lambda c: c["schedule"][1].update(duration=-1.0), "schedule[1].duration"),
        (lambda c: c["schedule"][0].update(t=1.0), "schedule[0].t"),
        (lambda c: c["schedule"][1].update(profile="wobbly"), "schedule[1].profile"),
        (lambda c: c["schedule"][1].update(when=3), "schedule[1].when"),
        (lambda c: c.update(on_failure="retry"), "on_failure"),
        (lambda c: c.update(name="../escaped"), "name"),
        (lambda c: c.update(dt=0.03), "dt"),
        (lambda c: c["schedule"][1].update(t=10.0), "schedule[1].t"),
        (lambda c: c["schedule"][1].update(duration=0.0001), "schedule[1].duration"),
        (lambda c: c["schedule"][1].update(stack=[]), "schedule[1].stack"),
        (lambda c: c["schedule"].insert(1, {"t": 4.0, "stack": [["ee"]]}), "schedule[2].t"),
    ],
)
def test_bad_top_level_input(mutate, key, tmp_path):
    raw = copy.deepcopy(base_case())
    mutate(raw)
    _expect(raw, key, tmp_path)


def test_overlapping_transitions_are_rejected(tmp_path):
    raw = base_case()
    raw["schedule"].append({"t": 4.2, "stack": [["ee"]]})
    err = _expect(raw, "schedule[2].t", tmp_path)
    assert "4.5" in err.expected


def test_invalid_toml_names_the_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("name = 'x'\nlevel = [\n")
    with pytest.raises(CaseError, match=r"broken\.toml"):
        load_case(p)


def test_unknown_case_name():
    with pytest.raises(CaseError, match="no_such_case"):
        load_case("no_such_case")


def test_two_cases_with_one_name_are_refused():
    from analyzer.case import check_unique_names

    case = load_case("planar_insertion_idv")
    with pytest.raises(CaseError, match="name"):
        check_unique_names([case, case])


def test_misspelt_case_and_stack_names_get_the_closest_matches():
    with pytest.raises(CaseError, match="did you mean 'planar_insertion_idv'"):
        load_case("planar_insertion_idvv")
    raw = base_case()
    raw["schedule"][1]["stack"] = [["ee"], ["lnk2"]]
    with pytest.raises(CaseError, match="did you mean 'link2'") as info:
        parse_case(raw, PLANAR)
    assert info.value.key == "schedule[1].stack[1]"


def test_initial_q_errors_print_plain_numbers():
    case = load_case("planar_insertion_idv")
    from analyzer.simulation import prepare

    short = dataclasses.replace(case, initial_q=case.initial_q[:2])
    with pytest.raises(CaseError) as info:
        prepare(short, codegen=False)
    assert info.value.key == "initial.q"
    assert str(info.value).endswith("got [0.3, 0.6]") and "np.float64" not in str(info.value)
