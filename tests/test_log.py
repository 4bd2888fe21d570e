"""Tests of analyzer.log: a synthetic run written by RunLogger (through RunLogger.write_steps,
as the run loop writes), read back by the official ``mcap`` reader (every message decoded
through the schemas in the file) and by read_run."""

from __future__ import annotations

import datetime
import json
import math
import signal
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from foxglove import messages as fm
from log_helpers import write_step
from mcap.reader import make_reader

from analyzer.errors import AnalyzerError, ModelError
from analyzer.log import TOPICS, RunLogger, read_run
from analyzer.log.foxglove import entity, obstacle_entity, quaternion_from_matrix
from analyzer.log.reader import LogDecoders, decode_metadata_value, protobuf_class
from analyzer.log.schemas import LOG_LEVELS
from analyzer.log.writer import metadata_value
from analyzer.provenance import environment_info
from analyzer.signals import sigint_deferred

DT = 1e-3  # s
STEPS = 300
LINKS = ("world", "base", "l1", "l2")
L1 = 0.5  # m, length of the first fake link
BAD_STEP = 150  # this step logs a NaN command


@dataclass(frozen=True)
class FakeVisual:
    """Stand-in for analyzer.model.Visual (duck typing)."""

    link: str
    origin: np.ndarray
    geometry: str
    size: tuple[float, ...]
    mesh: str | None = None
    rgba: tuple[float, float, float, float] | None = None


def rot_z(a: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    return T


def trans(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def fake_poses(q: np.ndarray) -> dict[str, np.ndarray]:
    """A planar 2R arm: base at the origin, l1 rotates by q0, l2 at L1 along l1 rotates by q1."""
    base = trans(0.0, 0.0, 0.1)
    l1 = base @ rot_z(q[0])
    l2 = l1 @ trans(L1, 0.0, 0.0) @ rot_z(q[1])
    return {"world": np.eye(4), "base": base, "l1": l1, "l2": l2}


VISUALS = (
    FakeVisual("base", trans(0.0, 0.0, -0.05), "box", (0.2, 0.3, 0.1), rgba=(1.0, 0.0, 0.0, 1.0)),
    FakeVisual("l1", trans(L1 / 2, 0.0, 0.0) @ rot_z(0.3), "cylinder", (0.02, L1)),
    FakeVisual("l2", np.eye(4), "sphere", (0.04,)),
    FakeVisual("l2", trans(0.1, 0.0, 0.0), "mesh", (0.001, 0.001, 0.001), mesh="meshes/l2.stl"),
)

CASE = {
    "name": "synthetic",
    "level": "velocity",
    "dt": DT,
    "schedule": [
        {"t": 0.0, "duration": 0.0, "stack": [["ee"]], "profile": "cubic"},
        {"t": 0.1, "duration": 0.05, "stack": [["ee"], ["posture"]], "profile": "cubic"},
    ],
    "tricky": "123",  # a string that parses as JSON
    "flag": True,
    "paper": {"figure": "Fig. 7", "inf": math.inf},
}


def q_of(k: int) -> np.ndarray:
    return np.array([math.sin(0.01 * k), 0.5 * math.cos(0.02 * k)])


def task_records(k: int) -> list[dict]:
    t = k * DT
    ee_value = np.array([math.cos(t), math.sin(t)])
    ee_target = np.array([1.0, 0.0])
    post_value = q_of(k)
    post_target = np.zeros(2)
    return [
        {
            "name": "ee",
            "level": 0,
            "activation": 1.0,
            "value": ee_value,
            "target": ee_target.tolist(),
            "error": (ee_target - ee_value).tolist(),
            "error_norm": float(np.linalg.norm(ee_target - ee_value)),
            "residual": 1e-3 * k,
            "truncated_residual": 1e-3 * k,
        },
        {
            "name": "posture",
            "level": 1 if t >= 0.1 else -1,
            "activation": float(np.clip((t - 0.1) / 0.05, 0.0, 1.0)),
            "value": post_value,
            "target": post_target,
            "error": post_target - post_value,
            "error_norm": np.float64(np.linalg.norm(post_value)),
            "residual": 0.5,
            "truncated_residual": None,  # the controller cannot provide it
        },
    ]


def command_of(k: int) -> np.ndarray:
    if k == BAD_STEP:
        return np.array([np.nan, 1.0])
    return np.array([0.1 * k, -0.2 * k])


def make_logger(path: Path, urdf: Path | None, **kw) -> RunLogger:
    return RunLogger(
        path,
        case=CASE,
        environment=None,
        urdf_path=urdf,
        link_names=LINKS,
        link_poses=fake_poses,
        visuals=VISUALS,
        extra_entities=[entity("marker", "world", metadata={"kind": "test"})],
        **kw,
    )


def log_step(log: RunLogger, k: int) -> bool:
    t = k * DT
    return write_step(
        log,
        t=t,
        q=q_of(k),
        dq=np.zeros(2),
        command=command_of(k),
        level="velocity",
        tasks=task_records(k),
        stack=[["ee"], ["posture"]] if t >= 0.1 else [["ee"]],
        step_time_s=1e-5 * (1 + k % 7),
        qp_count=1 + (t >= 0.1),
        status="ok" if k != BAD_STEP else "nan",
        found=k != BAD_STEP,
    )


@pytest.fixture(scope="module")
def urdf(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("robot") / "fake_arm.urdf"
    p.write_text('<?xml version="1.0"?>\n<robot name="fake"><link name="base"/></robot>\n')
    return p


@pytest.fixture(scope="module")
def run_file(tmp_path_factory, urdf) -> tuple[Path, list[bool], RunLogger]:
    path = tmp_path_factory.mktemp("run") / "run.mcap"
    oks = []
    with make_logger(path, urdf) as log:
        for k in range(STEPS):
            oks.append(log_step(log, k))
            if k == 100:
                log.event(0.1, "insertion: ee -> ee < posture")
        log.event(BAD_STEP * DT, "step failed", level="WARNING", name="solver")
    return path, oks, log


def decoded(msg):
    """An SDK message object decoded back through its own protobuf schema."""
    schema = type(msg).get_schema()
    return protobuf_class(schema.name, schema.data).FromString(msg.encode())


def read_all(path: Path):
    """Summary, (topic, schema, message, decoded message) in file order, metadata,
    attachments, read by the ``mcap`` reader with the decoders of the file's schemas."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[LogDecoders()])
        summary = reader.get_summary()
        msgs = [
            (ch.topic, sc, m, d)
            for sc, ch, m, d in reader.iter_decoded_messages(log_time_order=False)
        ]
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        atts = list(reader.iter_attachments())
    return summary, msgs, meta, atts


# ---------------------------------------------------------------- minimal JSON-schema check
_TYPES = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str),
    "boolean": lambda v: isinstance(v, bool),
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "number": lambda v: isinstance(v, int | float) and not isinstance(v, bool),
    "null": lambda v: v is None,
}


def schema_errors(schema: dict, value, path: str = "$", strict: bool = False) -> list[str]:
    """Errors of ``value`` against the subset of JSON schema our schemas use.

    ``strict``: every declared property must be present (our writer emits all of them).
    """
    errs: list[str] = []
    if "oneOf" in schema:
        if not any(
            value == alt["const"] and type(value) is type(alt["const"]) for alt in schema["oneOf"]
        ):
            errs.append(f"{path}: {value!r} not in enum")
        return errs
    types = schema.get("type")
    types = [types] if isinstance(types, str) else types
    if types and not any(_TYPES[t](value) for t in types):
        return [f"{path}: {value!r} is not {types}"]
    if "minimum" in schema and value is not None and value < schema["minimum"]:
        errs.append(f"{path}: {value} < minimum")
    if "maximum" in schema and value is not None and value > schema["maximum"]:
        errs.append(f"{path}: {value} > maximum")
    if isinstance(value, dict):
        props = schema.get("properties", {})
        required = list(props) if strict else schema.get("required", [])
        errs += [f"{path}: missing {k!r}" for k in required if k not in value]
        errs += [f"{path}: unexpected {k!r}" for k in value if k not in props]
        for k, v in value.items():
            if k in props:
                errs += schema_errors(props[k], v, f"{path}.{k}", strict)
    if isinstance(value, list) and "items" in schema:
        for i, v in enumerate(value):
            errs += schema_errors(schema["items"], v, f"{path}[{i}]", strict)
    return errs


def strict_json(data: bytes):
    def reject(name):
        raise AssertionError(f"non-JSON constant {name} in a message")

    return json.loads(data, parse_constant=reject)


def test_schema_checker_catches_errors():
    schema = TOPICS["solver"].schema
    good = {
        "timestamp": {"sec": 0, "nsec": 5},
        "t": 0.0,
        "step_time_s": None,
        "qp_count": 2,
        "status": "ok",
        "found": True,
    }
    assert schema_errors(schema, good) == []
    assert schema_errors(schema, {**good, "qp_count": 1.5})
    assert schema_errors(schema, {k: v for k, v in good.items() if k != "found"})
    assert schema_errors(schema, {**good, "timestamp": {"sec": 0, "nsec": 10**9}})
    assert schema_errors(TOPICS["state"].schema, {"level": "velocity"}, strict=True)
    with pytest.raises(ValueError, match="protobuf"):
        _ = TOPICS["events"].schema


# ---------------------------------------------------------------- the synthetic run
def test_schemas_json_for_ours_protobuf_for_foxglove_types(run_file):
    summary, _, _, _ = read_all(run_file[0])
    by_name = {s.name: s for s in summary.schemas.values()}
    sdk = {"foxglove.Log": fm.Log, "foxglove.FrameTransforms": fm.FrameTransforms}
    sdk["foxglove.SceneUpdate"] = fm.SceneUpdate
    assert set(by_name) == {"analyzer.State", "analyzer.Tasks", "analyzer.SolverStats", *sdk}
    for name, s in by_name.items():
        if name.startswith("analyzer."):
            assert s.encoding == "jsonschema"
            schema = json.loads(s.data)
            assert schema["type"] == "object" and schema["title"] == s.name
            assert s.data.decode() == next(
                t.schema_json for t in TOPICS.values() if t.schema_name == name
            )
        else:  # the SDK's official schema, a FileDescriptorSet holding the type
            assert s.encoding == "protobuf"
            assert s.data == sdk[name].get_schema().data
            assert protobuf_class(name, s.data).DESCRIPTOR.full_name == name
    for ch in summary.channels.values():
        topic = next(t for t in TOPICS.values() if t.topic == ch.topic)
        assert ch.message_encoding == topic.message_encoding
        assert ch.message_encoding == (
            "json"
            if ch.topic.startswith("/analyzer/") and ch.topic != "/analyzer/events"
            else "protobuf"
        )
    topics = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    assert topics == {t.topic: t.schema_name for t in TOPICS.values()}
    own = [json.loads(s.data) for n, s in by_name.items() if n.startswith("analyzer.")]
    optional = {"first_call", "qp_retries", "violated_levels"}  # added later: older logs lack them
    assert all(set(s["required"]) == set(s["properties"]) - optional for s in own)
    levels = protobuf_class("foxglove.Log", by_name["foxglove.Log"].data).Level
    assert dict(levels.items()) == LOG_LEVELS


def test_every_message_decodes_through_the_schemas_in_the_file(run_file):
    _, msgs, _, _ = read_all(run_file[0])
    schemas = {}
    for topic, sc, m, d in msgs:
        if sc.encoding == "jsonschema":
            schema = schemas.setdefault(sc.name, json.loads(sc.data))
            assert d == strict_json(m.data)
            errs = schema_errors(schema, d, topic, strict=True)
            assert errs == [], errs[:5]
        else:  # protobuf: the bytes are exactly the decoded message's encoding
            assert type(d).DESCRIPTOR.full_name == sc.name
            assert d.SerializeToString() == m.data
        assert m.publish_time == m.log_time


def test_message_counts_and_shared_log_times(run_file):
    summary, msgs, _, _ = read_all(run_file[0])
    counts = {}
    times: dict[str, list[int]] = {}
    for topic, _, m, _ in msgs:
        counts[topic] = counts.get(topic, 0) + 1
        times.setdefault(topic, []).append(m.log_time)
    n_tf = len(range(0, STEPS, 10))  # 100 Hz of simulated time at dt = 1 ms
    assert counts == {
        "/analyzer/state": STEPS,
        "/analyzer/tasks": STEPS,
        "/analyzer/solver": STEPS,
        "/analyzer/events": 2,
        "/tf": n_tf,
        "/scene": 1,
    }
    stats = summary.statistics
    assert stats.message_count == sum(counts.values())
    expected_ns = [round(k * DT * 1e9) for k in range(STEPS)]
    for topic in ("/analyzer/state", "/analyzer/tasks", "/analyzer/solver"):
        assert sorted(times[topic]) == expected_ns
    tf = np.diff(sorted(times["/tf"]))
    assert np.all(tf >= 1e7)  # at most 100 Hz
    assert times["/scene"] == [0]


def test_state_message_fields_match_the_step(run_file):
    _, msgs, _, _ = read_all(run_file[0])
    states = sorted((m.log_time, d) for t, _, m, d in msgs if t == "/analyzer/state")
    for k in (0, 17, 299):
        ns, s = states[k]
        assert s["timestamp"] == {"sec": ns // 10**9, "nsec": ns % 10**9}
        assert s["t"] == pytest.approx(k * DT, abs=1e-12)
        np.testing.assert_allclose(s["q"], q_of(k), atol=1e-15)
        np.testing.assert_allclose(s["command"], command_of(k), atol=1e-15)


def test_non_finite_gives_false_and_null(run_file):
    path, oks, _ = run_file
    assert [k for k, ok in enumerate(oks) if not ok] == [BAD_STEP]
    _, msgs, _, _ = read_all(path)
    raw = [
        m
        for t, _, m, _ in msgs
        if t == "/analyzer/state" and m.log_time == round(BAD_STEP * DT * 1e9)
    ]
    assert strict_json(raw[0].data)["command"] == [None, 1.0]
    for _, sc, m, _ in msgs:
        if sc.encoding == "jsonschema":
            assert b"NaN" not in m.data and b"Infinity" not in m.data


def test_tf_transforms_match_the_link_poses(run_file):
    _, msgs, _, _ = read_all(run_file[0])
    tfs = sorted(((m.log_time, d) for t, _, m, d in msgs if t == "/tf"), key=lambda x: x[0])
    ns, msg = tfs[7]
    k = round(ns * 1e-9 / DT)
    poses = fake_poses(q_of(k))
    children = [tr.child_frame_id for tr in msg.transforms]
    assert children == ["base", "l1", "l2"]  # the 'world' link is not its own child
    for tr in msg.transforms:
        assert tr.parent_frame_id == "world"
        assert tr.timestamp.ToNanoseconds() == ns
        T = poses[tr.child_frame_id]
        r = tr.rotation
        R = pin.Quaternion(r.w, r.x, r.y, r.z).toRotationMatrix()
        np.testing.assert_allclose(R, T[:3, :3], atol=1e-12)
        p = tr.translation
        np.testing.assert_allclose([p.x, p.y, p.z], T[:3, 3], atol=1e-15)


def xyz(v) -> list[float]:
    return [v.x, v.y, v.z]


def test_scene_built_from_visuals(run_file, urdf):
    _, msgs, _, _ = read_all(run_file[0])
    (scene,) = [d for t, _, _, d in msgs if t == "/scene"]
    assert list(scene.deletions) == []
    ents = {e.id: e for e in scene.entities}
    assert set(ents) == {"visual/base", "visual/l1", "visual/l2", "marker"}
    base, l1, l2 = ents["visual/base"], ents["visual/l1"], ents["visual/l2"]
    assert base.frame_id == "base" and base.frame_locked is True
    assert base.lifetime.ToNanoseconds() == 0
    assert xyz(base.cubes[0].size) == pytest.approx([0.2, 0.3, 0.1])
    c = base.cubes[0].color
    assert [c.r, c.g, c.b, c.a] == [1.0, 0.0, 0.0, 1.0]
    assert base.cubes[0].pose.position.z == pytest.approx(-0.05)
    cyl = l1.cylinders[0]
    assert xyz(cyl.size) == pytest.approx([0.04, 0.04, L1])
    o = cyl.pose.orientation
    R = pin.Quaternion(o.w, o.x, o.y, o.z).toRotationMatrix()
    np.testing.assert_allclose(R, rot_z(0.3)[:3, :3], atol=1e-12)
    assert xyz(l2.spheres[0].size) == pytest.approx([0.08, 0.08, 0.08])
    mesh = l2.models[0]
    assert mesh.url == (urdf.parent / "meshes" / "l2.stl").resolve().as_uri()
    assert mesh.media_type == "model/stl" and mesh.data == b""
    assert xyz(mesh.scale) == pytest.approx([0.001, 0.001, 0.001])
    assert mesh.override_color is False
    assert [(kv.key, kv.value) for kv in ents["marker"].metadata] == [("kind", "test")]


def test_chunks_are_zstd_and_indexed(run_file):
    summary, _, _, _ = read_all(run_file[0])
    assert summary.chunk_indexes
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert all(c.message_index_offsets for c in summary.chunk_indexes)
    assert summary.statistics.chunk_count == len(summary.chunk_indexes)
    with open(run_file[0], "rb") as f:  # CRCs valid when read sequentially
        n = sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages())
    assert n == summary.statistics.message_count


def test_metadata_and_attachment(run_file, urdf):
    _, _, meta, atts = read_all(run_file[0])
    case = meta["analyzer.case"]
    assert all(isinstance(v, str) for v in case.values())
    assert case["name"] == "synthetic"  # plain strings stay readable in Foxglove
    assert json.loads(case["schedule"]) == CASE["schedule"]
    assert case["tricky"] == '"123"'
    env = meta["analyzer.environment"]
    assert {"python", "casadi", "pinocchio", "numpy", "cpu", "cores"} <= set(env)
    assert env["numpy"] == np.__version__
    (att,) = atts
    assert att.name == "fake_arm.urdf" and att.media_type == "application/xml"
    assert att.data == urdf.read_bytes()


def test_read_run_round_trip(run_file):
    path, _, log = run_file
    run = read_run(path)
    assert run.complete and run.steps == STEPS
    np.testing.assert_allclose(run.t, np.arange(STEPS) * DT, atol=1e-12)
    assert run.q.shape == (STEPS, 2)
    np.testing.assert_allclose(run.q[42], q_of(42), atol=1e-15)
    assert np.isnan(run.command[BAD_STEP, 0]) and run.command[BAD_STEP, 1] == 1.0
    np.testing.assert_allclose(run.command[BAD_STEP + 1], command_of(BAD_STEP + 1))
    assert run.found.dtype == bool and not run.found[BAD_STEP] and run.found.sum() == STEPS - 1
    assert run.status[BAD_STEP] == "nan"
    assert run.qp_count[99] == 1 and run.qp_count[100] == 2
    np.testing.assert_allclose(run.step_time_s[:7], 1e-5 * np.arange(1, 8))
    assert list(run.tasks) == ["ee", "posture"]
    ee, post = run.tasks["ee"], run.tasks["posture"]
    assert ee.value.shape == (STEPS, 2) and ee.dim == 2
    np.testing.assert_allclose(ee.value[10], [math.cos(0.01), math.sin(0.01)])
    assert post.level[99] == -1 and post.level[100] == 1
    np.testing.assert_allclose(post.activation[125], 0.5, atol=1e-12)
    assert np.all(np.isnan(post.truncated_residual))
    np.testing.assert_allclose(ee.truncated_residual, 1e-3 * np.arange(STEPS))
    assert run.stacks[99] == (("ee",),) and run.stacks[100] == (("ee",), ("posture",))
    assert [(e.t, e.level, e.name) for e in run.events] == [
        (pytest.approx(0.1), "INFO", "schedule"),
        (pytest.approx(0.15), "WARNING", "solver"),
    ]
    assert run.case["schedule"] == CASE["schedule"] and run.case["tricky"] == "123"
    assert run.case["paper"]["inf"] == math.inf and run.case["flag"] is True
    assert run.environment["cores"] == environment_info()["cores"]
    assert run.events[0].message == "insertion: ee -> ee < posture"
    assert run.control_level == "velocity" and run.name == "synthetic"
    assert run.attachments == ("fake_arm.urdf",)
    assert log.log_time_s > 0.0 and log.steps == STEPS


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_crash_leaves_an_indexed_file(tmp_path, exc):
    path = tmp_path / "run.mcap"
    n = 37
    with pytest.raises(type(exc)), make_logger(path, None) as log:
        for k in range(n):
            log_step(log, k)
        raise exc
    summary, msgs, _, _ = read_all(path)
    assert summary is not None and summary.chunk_indexes  # finished: summary and index
    assert sum(1 for t, _, _, _ in msgs if t == "/analyzer/state") == n
    run = read_run(path)
    assert run.complete and run.steps == n
    np.testing.assert_allclose(run.t, np.arange(n) * DT, atol=1e-12)


def test_truncated_file_is_read_best_effort(tmp_path):
    path = tmp_path / "run.mcap"
    with make_logger(path, None, chunk_size=4096) as log:
        for k in range(STEPS):
            log_step(log, k)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(0.6 * len(data))])
    run = read_run(cut)
    assert not run.complete
    assert 0 < run.steps < STEPS
    np.testing.assert_allclose(run.t, np.arange(run.steps) * DT, atol=1e-12)  # a prefix
    np.testing.assert_allclose(run.q, np.array([q_of(k) for k in range(run.steps)]), atol=1e-15)
    assert run.case["name"] == "synthetic"


def test_errors_name_what_is_wrong(tmp_path):
    bad = (FakeVisual("nowhere", np.eye(4), "box", (1.0, 1.0, 1.0)),)
    short = (FakeVisual("l1", np.eye(4), "cylinder", (0.1,)),)
    for visuals, match in ((bad, "nowhere"), (short, "2 size numbers")):
        with pytest.raises(ModelError, match=match):
            RunLogger(
                tmp_path / "x.mcap",
                case={},
                environment={},
                urdf_path=None,
                link_names=LINKS,
                link_poses=fake_poses,
                visuals=visuals,
            )
    log = make_logger(tmp_path / "y.mcap", None)
    with pytest.raises(RuntimeError, match="outside"):
        log.event(0.0, "too early")
    with log:
        with pytest.raises(ValueError, match="level"):
            log.event(0.0, "x", level="LOUD")
        with pytest.raises(ValueError, match="t: expected"):
            log.event(-1.0, "before the start")
    assert read_run(tmp_path / "y.mcap").steps == 0


# ---------------------------------------------------------------- helpers
def test_quaternion_matches_pinocchio():
    rng = np.random.default_rng(3)
    mats = [pin.exp3(rng.normal(size=3)) for _ in range(50)]
    mats += [pin.exp3(np.pi * v / np.linalg.norm(v)) for v in rng.normal(size=(20, 3))]
    mats += [np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]
    for R in mats:
        x, y, z, w = quaternion_from_matrix(R)
        ref = pin.Quaternion(R).coeffs()  # (x, y, z, w)
        ref = -ref if ref[3] < 0 else ref
        assert w >= 0.0
        np.testing.assert_allclose(pin.Quaternion(w, x, y, z).toRotationMatrix(), R, atol=1e-12)
        if ref[3] > 1e-9:  # the sign is unique only away from w = 0
            np.testing.assert_allclose([x, y, z, w], ref, atol=1e-12)


def test_obstacle_entities():
    s = decoded(obstacle_entity({"name": "ball", "center": [1.0, 2.0, 3.0], "radius": 0.1}))
    assert s.id == "obstacle/ball" and s.frame_id == "world"
    assert xyz(s.spheres[0].size) == pytest.approx([0.2, 0.2, 0.2])
    assert xyz(s.spheres[0].pose.position) == [1.0, 2.0, 3.0]
    assert 0.0 < s.spheres[0].color.a < 1.0 and list(s.cylinders) == []
    p0, p1 = np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.3, 0.4])
    geometry = {"name": "bar", "kind": "capsule", "center": p0, "center_end": p1, "radius": 0.05}
    c = decoded(obstacle_entity(geometry))
    (cyl,) = c.cylinders
    assert cyl.size.z == pytest.approx(0.5)
    o = cyl.pose.orientation
    R = pin.Quaternion(o.w, o.x, o.y, o.z).toRotationMatrix()
    np.testing.assert_allclose(R[:, 2], (p1 - p0) / 0.5, atol=1e-12)
    np.testing.assert_allclose(xyz(cyl.pose.position), 0.5 * (p0 + p1))
    assert len(c.spheres) == 2
    with pytest.raises(ValueError, match="radius"):
        obstacle_entity({"name": "x", "center": [0, 0, 0]})
    with pytest.raises(ValueError, match="center"):
        obstacle_entity({"name": "x", "radius": 0.1})


@pytest.mark.parametrize(
    "value", ["plain", "123", "true", "null", '"quoted"', "", 1.5, [1, "a"], {"a": [1]}]
)
def test_metadata_values_round_trip(value):
    s = metadata_value(value)
    assert isinstance(s, str)
    assert decode_metadata_value(s) == value


def test_layout_references_logged_topics():
    layout_path = Path(__file__).resolve().parents[1] / "analyzer" / "data" / "layout.json"
    layout = json.loads(layout_path.read_text())
    panels = set(layout["configById"])

    def leaves(node):
        if isinstance(node, str):
            return [node]
        return leaves(node["first"]) + leaves(node["second"])

    assert set(leaves(layout["layout"])) == panels
    topics = {t.topic for t in TOPICS.values()}
    text = json.dumps(layout["configById"])
    referenced = {t for t in topics if f'"{t}"' in text or f'"{t}.' in text}
    assert topics - referenced == {"/tf"}  # transforms are used implicitly by the 3D panel
    for cfg in layout["configById"].values():
        for p in cfg.get("paths", []):
            assert p["value"].split(".")[0] in topics, p["value"]


def test_metadata_of_non_json_types_is_stored_as_text():
    day = datetime.date(2024, 5, 1)
    assert decode_metadata_value(metadata_value({"when": day})) == {"when": "2024-05-01"}


def test_sigint_is_deferred_to_the_end_of_the_block():
    done = []
    with pytest.raises(KeyboardInterrupt), sigint_deferred():
        signal.raise_signal(signal.SIGINT)
        done.append("after the signal")  # still runs: the signal waits for the block end
    assert done == ["after the signal"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_not_an_mcap_file(tmp_path):
    p = tmp_path / "run.mcap"
    p.write_bytes(b"not an mcap file at all")
    with pytest.raises(AnalyzerError, match="MCAP"):
        read_run(p)


def test_meshes_that_resolve_locally_are_embedded(tmp_path, monkeypatch):
    from analyzer.log.foxglove import resolve_mesh, visual_primitive

    pkg = tmp_path / "ws" / "my_robot_description"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "urdf").mkdir()
    (pkg / "meshes" / "base.stl").write_bytes(b"solid base\nendsolid base\n")
    urdf_dir = pkg / "urdf"
    ref = "package://my_robot_description/meshes/base.stl"
    assert resolve_mesh(ref, urdf_dir) == pkg / "meshes" / "base.stl"  # a parent holds the package
    assert resolve_mesh("../meshes/base.stl", urdf_dir).resolve() == pkg / "meshes" / "base.stl"
    assert resolve_mesh("package://other/x.stl", urdf_dir) is None
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "ws"))
    assert resolve_mesh(ref, tmp_path / "elsewhere") == pkg / "meshes" / "base.stl"
    kind, model = visual_primitive(FakeVisual("l", np.eye(4), "mesh", (), mesh=ref), urdf_dir)
    prim = decoded(model)
    assert kind == "models" and prim.url == ref and prim.media_type == "model/stl"
    assert prim.data == (pkg / "meshes" / "base.stl").read_bytes()
    _, missing = visual_primitive(
        FakeVisual("l", np.eye(4), "mesh", (), mesh="package://other/x.stl"), urdf_dir
    )
    missing = decoded(missing)
    assert missing.data == b"" and missing.url == "package://other/x.stl"
