"""Fuzzing the case reader (hypothesis): a valid Case or a CaseError with a key path.

Random TOML documents (in memory and as text), random structural mutations of the
shipped cases (a value replaced, a key deleted or added, at any depth) and random text
mutations of the shipped case files must give a :class:`Case` from
:func:`analyzer.case.parse_case` / :func:`analyzer.case.load_case` or a
:class:`CaseError` whose key path is in its message, never another exception.
"""

from __future__ import annotations

import copy
import datetime
import tempfile
import tomllib
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analyzer.case import _TOP_KEYS, Case, list_cases, load_case, parse_case
from analyzer.errors import CaseError

SHIPPED = {p.name: p.read_text(encoding="utf-8") for p in list_cases()}
FUZZ = settings(
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
KNOWN_KEYS = sorted(_TOP_KEYS | {"q", "dq", "t", "stack", "tf_rate_hz", "type", "frame"})

# TOML values: every type tomllib returns (no null), nested arrays and tables
toml_scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(
        ["velocity", "torque", "hqp", "idv", "ee", "cubic", "hold", "robots/panda.urdf"]
    ),
    st.dates(),
    st.datetimes(timezones=st.none() | st.just(datetime.UTC)),
    st.times(),
)
extremes = st.one_of(  # values that break arithmetic and the file system
    st.sampled_from([1e308, -1e308, 5e-324, 1e-300, -0.0, 2**63 - 1, -(2**63), 10**12]),
    st.text(alphabet="ab/.", min_size=256, max_size=3000),  # a path or file name too long
    st.text(alphabet="ab/\x00", min_size=1, max_size=10),  # NUL bytes
)
toml_keys = st.sampled_from(KNOWN_KEYS) | st.text(min_size=1, max_size=8)
toml_values = st.recursive(
    toml_scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(toml_keys, inner, max_size=5),
    max_leaves=25,
)
new_values = extremes | toml_values


def classify(read: Callable[[], Case]) -> str:
    """Run ``read``: ``valid`` for a Case, ``error`` for a CaseError naming its key path."""
    try:
        case = read()
    except CaseError as exc:
        assert isinstance(exc.key, str) and exc.key, "a CaseError names a key path"
        assert exc.key in str(exc) and exc.expected in str(exc)
        return "error"
    assert isinstance(case, Case) and case.steps >= 1 and case.schedule[0].t == 0.0
    return "valid"


def run_fuzz(body: Callable[..., str], *strategies: st.SearchStrategy) -> Counter[str]:
    """Run ``body`` on examples of ``strategies``; count the outcomes (and print them)."""
    tried: Counter[str] = Counter()

    @FUZZ
    @given(st.tuples(*strategies))
    def check(args: tuple) -> None:
        tried[body(*args)] += 1

    check()
    print(f"{body.__name__}: {sum(tried.values())} examples, {dict(tried)}")
    assert sum(tried.values()) >= 50
    return tried


PLAUSIBLE = {  # per top-level key, values a case could have (0-2 keys are then randomised)
    "name": st.sampled_from(["fuzz", "a.b-c_1"]),
    "robot": st.sampled_from(["robots/planar3.urdf", "robots/panda.urdf"]),
    "level": st.sampled_from(["velocity", "acceleration", "torque"]),
    "controller": st.sampled_from(["idv", "hqp", "null_space"]),
    "duration": st.sampled_from([0.5, 1.0, 2]),
    "dt": st.sampled_from([0.0005, 0.001, 0.25]),
    "initial": st.fixed_dictionaries(
        {"q": st.lists(st.floats(-3.0, 3.0), min_size=1, max_size=7)},
    ),
    "tasks": st.just([{"name": "ee"}, {"name": "p"}]),
    "schedule": st.lists(  # increasing times from 0, each stack a permutation of a subset
        st.fixed_dictionaries(
            {
                "stack": st.permutations(["ee", "p"]).flatmap(
                    lambda names: st.integers(1, 2).map(lambda n: [[name] for name in names[:n]])
                )
            },
            optional={"duration": st.sampled_from([0.0, 0.05, 0.1]), "profile": st.just("cubic")},
        ),
        min_size=1,
        max_size=3,
    ).map(lambda entries: [{"t": 0.3 * i, **entry} for i, entry in enumerate(entries)]),
}


def test_random_documents():
    plausible = st.tuples(
        st.fixed_dictionaries(PLAUSIBLE), st.dictionaries(toml_keys, new_values, max_size=2)
    ).map(lambda docs: {**docs[0], **docs[1]})  # a plausible case with 0-2 keys random
    doc = st.dictionaries(toml_keys, new_values, max_size=12) | plausible

    def random_document(raw: dict) -> str:
        return classify(lambda: parse_case(raw, Path("fuzz.toml")))

    tried = run_fuzz(random_document, doc)
    assert tried["error"] > 0 and tried["valid"] > 0


def _paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path (keys and indices) inside nested dicts and lists, the root included."""
    out = [prefix]
    items = (
        obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    )
    for k, v in items:
        out += _paths(v, (*prefix, k))
    return out


def _at(obj: Any, path: tuple) -> Any:
    for k in path:
        obj = obj[k]
    return obj


def mutate(raw: dict, data: st.DataObject) -> dict:
    """1-3 random edits of a parsed case: replace, delete or add, anywhere."""
    raw = copy.deepcopy(raw)
    for _ in range(data.draw(st.integers(1, 3), label="edits")):
        paths = _paths(raw)
        if data.draw(st.booleans(), label="top level"):  # half of the edits on a top key
            paths = [p for p in paths if len(p) <= 1]
        path = data.draw(st.sampled_from(paths), label="path")
        node = _at(raw, path)
        action = data.draw(st.sampled_from(["replace", "delete", "add"]), label="action")
        if action == "add" and isinstance(node, dict):
            node[data.draw(toml_keys, label="key")] = data.draw(new_values, label="value")
        elif action == "add" and isinstance(node, list):
            node.insert(data.draw(st.integers(0, len(node))), data.draw(new_values))
        elif path and action == "delete":
            del _at(raw, path[:-1])[path[-1]]
        elif path:
            _at(raw, path[:-1])[path[-1]] = data.draw(new_values, label="value")
    return raw


def test_structural_mutations_of_shipped_cases():
    parsed = {name: tomllib.loads(text) for name, text in SHIPPED.items()}
    root = next(iter(list_cases())).parent

    def structural_mutation(name: str, data: st.DataObject) -> str:
        raw = mutate(parsed[name], data)
        return classify(lambda: parse_case(raw, root / name))

    tried = run_fuzz(structural_mutation, st.sampled_from(sorted(parsed)), st.data())
    assert tried["error"] > 0 and tried["valid"] > 0


def mutate_text(text: str, data: st.DataObject) -> bytes:
    """1-3 random edits of a case file's bytes: delete, insert, duplicate or overwrite."""
    raw = text.encode("utf-8")
    for _ in range(data.draw(st.integers(1, 3), label="edits")):
        i = data.draw(st.integers(0, len(raw)), label="at")
        j = data.draw(st.integers(i, min(len(raw), i + 40)), label="to")
        action = data.draw(st.sampled_from(["delete", "insert", "duplicate", "overwrite"]))
        piece = data.draw(
            st.binary(max_size=8)
            | st.text(max_size=8).map(str.encode)
            | st.sampled_from([b"=", b"[", b"]", b'"', b"\n", b"[[tasks]]\n", b"-1", b"nan"]),
            label="piece",
        )
        if action == "delete":
            raw = raw[:i] + raw[j:]
        elif action == "insert":
            raw = raw[:i] + piece + raw[i:]
        elif action == "duplicate":
            raw = raw[:j] + raw[i:j] + raw[j:]
        else:
            raw = raw[:i] + piece + raw[i + len(piece) :]
    return raw


def test_text_mutations_of_shipped_case_files():
    folder = Path(tempfile.mkdtemp(prefix="case_fuzz_"))
    robots = next(iter(list_cases())).parent.parent / "robots"
    (folder / "robots").symlink_to(robots)  # the cases' robot paths resolve from here too

    def text_mutation(name: str, data: st.DataObject) -> str:
        path = folder / name
        path.write_bytes(mutate_text(SHIPPED[name], data))
        return classify(lambda: load_case(path))

    tried = run_fuzz(text_mutation, st.sampled_from(sorted(SHIPPED)), st.data())
    assert tried["error"] > 0 and tried["valid"] > 0


@pytest.mark.parametrize(
    ("changes", "key"),
    [
        ({"duration": 1e308}, "dt"),  # duration / dt = inf: round() raised OverflowError
        ({"dt": 5e-324}, "dt"),
        ({"duration": 2.0**70}, "dt"),  # > MAX_STEPS steps
        ({"robot": "x" * 5000}, "robot"),  # ENAMETOOLONG from is_file()
        ({"robot": "a/" + "b" * 300 + ".urdf"}, "robot"),
        ({"name": "n" * 256}, "name"),  # not a possible folder name
    ],
)
def test_reader_bugs_found_by_fuzzing(changes, key):
    raw = {**tomllib.loads(SHIPPED["planar_insertion_idv.toml"]), **changes}
    with pytest.raises(CaseError) as info:
        parse_case(raw, Path("fuzz.toml"))
    assert info.value.key == key


def test_case_names_too_long_for_the_os_are_not_found():
    with pytest.raises(CaseError) as info:
        load_case("c" * 5000)
    assert info.value.key == "case"
