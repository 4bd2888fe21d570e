"""The error hierarchy's message helpers: plain numbers and closest-name suggestions."""

from __future__ import annotations

import numpy as np

from analyzer.errors import CaseError, closest_names, did_you_mean, plain


def test_case_error_prints_numpy_values_as_plain_numbers():
    value = [np.float64(0.0), np.float64(1.5), np.int64(2)]
    err = CaseError("cases/x.toml", "initial.q", "3 numbers", value)
    assert str(err) == "cases/x.toml: initial.q: expected 3 numbers, got [0.0, 1.5, 2]"
    assert "np." not in str(CaseError(None, "q", "x", np.array([[1.0, 2.0]])))
    assert err.value is value  # the attribute keeps the offending object itself


def test_plain_converts_nested_containers_and_leaves_other_values():
    got = plain({"a": (np.float32(0.5), [np.bool_(True)]), "b": "text"})
    assert got == {"a": (0.5, [True]), "b": "text"}
    assert type(got["a"][0]) is float and type(got["a"][1][0]) is bool
    assert plain(None) is None


def test_closest_names_by_similarity_case_insensitive():
    known = ["panda_link7", "panda_link8", "ee", "link3_point"]
    assert closest_names("panda_lnk8", known)[0] == "panda_link8"
    assert closest_names("EE", known) == ["ee"]
    assert closest_names("gripper_camera", known) == []
    assert did_you_mean("gripper_camera", known) == ""
    assert did_you_mean("EE", known) == "did you mean 'ee'?"
