"""Tests of analyzer.codegen: compiled == interpreted, the cache, strict C, exported packages.

References are independent of the code under test: closed-form planar kinematics and a
KKT solve written here in numpy, and Pinocchio for the robot models.
"""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from analyzer import c_package, codegen, export
from analyzer.errors import AnalyzerError, ModelError, SolverError
from analyzer.model.paths import resolve_robot

L1, L2 = 1.0, 0.7  # link lengths of the planar 2-link test arm, m
QP_OPTIONS = {
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-12, "eps_rel": 1e-12, "polish": True}},
    "qpoases": {"printLevel": "none"},
}
STRICT_C = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-Wno-unused-parameter")


def planar_functions() -> tuple[ca.Function, ca.Function, ca.Function]:
    """fk (q -> p), jac (q -> J), jdqd ((q, dq) -> (J̇ dq, sparse diag(dq))) as SX Functions.

    J and J̇q̇ come from CasADi's AD, so the closed forms below are an independent check.
    """
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    p = ca.vertcat(
        L1 * ca.cos(q[0]) + L2 * ca.cos(q[0] + q[1]),
        L1 * ca.sin(q[0]) + L2 * ca.sin(q[0] + q[1]),
    )
    J = ca.jacobian(p, q)
    fk = ca.Function("fk", [q], [p], ["q"], ["p"])
    jac = ca.Function("jac_p", [q], [J], ["q"], ["J"])
    jdqd = ca.Function(
        "jdqd", [q, dq], [ca.jtimes(J @ dq, q, dq), ca.diag(dq)], ["q", "dq"], ["a", "D"]
    )
    return fk, jac, jdqd


def planar_reference(q: np.ndarray, dq: np.ndarray) -> dict[str, np.ndarray]:
    """Closed-form p, J, J̇q̇ of the 2-link arm (numpy, written independently)."""
    c1, s1 = np.cos(q[0]), np.sin(q[0])
    c12, s12 = np.cos(q[0] + q[1]), np.sin(q[0] + q[1])
    w1, w12 = dq[0], dq[0] + dq[1]
    return {
        "p": np.array([L1 * c1 + L2 * c12, L1 * s1 + L2 * s12]),
        "J": np.array([[-L1 * s1 - L2 * s12, -L2 * s12], [L1 * c1 + L2 * c12, L2 * c12]]),
        "a": np.array([-L1 * c1 * w1**2 - L2 * c12 * w12**2, -L1 * s1 * w1**2 - L2 * s12 * w12**2]),
        "D": np.diag(dq),
    }


def qp_function(plugin: str) -> ca.Function:
    """g -> x of min ½xᵀHx + gᵀx s.t. a x = 1 (bounds inactive), an MX Function."""
    H = ca.DM([[2.0, 0.5, 0.0], [0.5, 1.5, 0.2], [0.0, 0.2, 1.0]])
    a = ca.DM([[1.0, 1.0, 1.0]])
    solver = ca.conic(
        "s", plugin, {"h": H.sparsity(), "a": a.sparsity()}, QP_OPTIONS.get(plugin, {})
    )
    g = ca.MX.sym("g", 3)
    x = solver(h=H, g=g, a=a, lba=1, uba=1, lbx=-10, ubx=10)["x"]
    return ca.Function(f"qp_{plugin}", [g], [x], ["g"], ["x"])


def kkt_solution(g: np.ndarray) -> np.ndarray:
    """The equality-constrained QP of :func:`qp_function` solved by its KKT system."""
    H = np.array([[2.0, 0.5, 0.0], [0.5, 1.5, 0.2], [0.0, 0.2, 1.0]])
    a = np.ones((1, 3))
    K = np.block([[H, a.T], [a, np.zeros((1, 1))]])
    return np.linalg.solve(K, np.concatenate([-g, [1.0]]))[:3]


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A private cache folder, installed as ANALYZER_CACHE_DIR."""
    folder = tmp_path / "cache"
    monkeypatch.setenv(codegen.CACHE_ENV, str(folder))
    return folder


def libraries(folder: Path) -> dict[Path, int]:
    """The cached libraries and their mtimes (ns)."""
    return {p: p.stat().st_mtime_ns for p in folder.glob("*.so")}


def test_compiled_equals_interpreted(cache: Path) -> None:
    rng = np.random.default_rng(0)
    for f in planar_functions():
        compiled = codegen.compile_function(f)
        assert compiled.name() == f.name()
        assert compiled.name_in() == f.name_in() and compiled.name_out() == f.name_out()
        for _ in range(20):
            args = [rng.uniform(-3, 3, f.nnz_in(i)) for i in range(f.n_in())]
            for want, got in zip(f.call(args), compiled.call(args), strict=True):
                np.testing.assert_allclose(np.array(got), np.array(want), rtol=0, atol=1e-12)


def test_second_call_and_fresh_process_reuse_the_cache(cache: Path) -> None:
    fk = planar_functions()[0]
    before = codegen.compile_count()
    codegen.compile_function(fk)
    assert codegen.compile_count() == before + 1
    built = libraries(cache)
    assert len(built) == 1
    again = codegen.compile_function(fk)
    assert codegen.compile_count() == before + 1
    np.testing.assert_allclose(
        np.array(again([0.3, -0.2])).ravel(),
        planar_reference(np.array([0.3, -0.2]), np.zeros(2))["p"],
        atol=1e-12,
    )
    script = (
        "import sys; sys.path.insert(0, sys.argv[1])\n"
        "from test_codegen import planar_functions\n"
        "from analyzer import codegen\n"
        "f = codegen.compile_function(planar_functions()[0])\n"
        "print(codegen.compile_count(), float(f([0.3, -0.2])[0]))\n"
    )
    env = dict(os.environ, **{codegen.CACHE_ENV: str(cache)})
    done = subprocess.run(
        [sys.executable, "-c", script, str(Path(__file__).parent)],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    count, value = done.stdout.split()
    assert count == "0"
    assert float(value) == pytest.approx(L1 * np.cos(0.3) + L2 * np.cos(0.1), abs=1e-12)
    assert libraries(cache) == built  # same files, untouched


def test_flags_change_the_hash(cache: Path) -> None:
    fk = planar_functions()[0]
    before = codegen.compile_count()
    codegen.compile_function(fk, flags=("-O1",))
    codegen.compile_function(fk, flags=("-O0",))
    events = codegen.compile_events()[before:]
    assert len(events) == 2
    assert events[0].digest != events[1].digest
    assert "-O0" in events[1].command and "-O0" not in events[0].command
    assert len(libraries(cache)) == 2


def test_compile_functions_builds_one_library(tmp_path: Path) -> None:
    functions = planar_functions()
    before = codegen.compile_count()
    compiled = codegen.compile_functions(functions, "planar", cache_dir=tmp_path)
    assert codegen.compile_count() == before + 1
    assert sorted(compiled) == sorted(f.name() for f in functions)
    assert len(list(tmp_path.glob("*.so"))) == 1
    q, dq = np.array([0.4, 1.1]), np.array([-0.5, 2.0])
    ref = planar_reference(q, dq)
    np.testing.assert_allclose(np.array(compiled["fk"](q)).ravel(), ref["p"], atol=1e-12)
    np.testing.assert_allclose(np.array(compiled["jac_p"](q)), ref["J"], atol=1e-12)
    a, D = compiled["jdqd"](q, dq)
    np.testing.assert_allclose(np.array(a).ravel(), ref["a"], atol=1e-12)
    np.testing.assert_allclose(np.array(D), ref["D"], atol=1e-12)


def test_duplicate_names_and_bad_library_name_raise(tmp_path: Path) -> None:
    fk = planar_functions()[0]
    with pytest.raises(AnalyzerError, match="repeated"):
        codegen.compile_functions([fk, fk], "twice", cache_dir=tmp_path)
    with pytest.raises(AnalyzerError, match="C identifier"):
        codegen.compile_functions([fk], "not-a-name", cache_dir=tmp_path)


def test_switch_gives_the_same_numbers(cache: Path) -> None:
    jac = planar_functions()[1]
    assert codegen.maybe_compile(jac, enabled=False) is jac
    assert codegen.CodegenSettings(enabled=False).apply(jac) is jac
    compiled = codegen.CodegenSettings(enabled=True).apply(jac)
    assert compiled is not jac and compiled.is_a("External")
    rng = np.random.default_rng(1)
    for q in rng.uniform(-3, 3, (20, 2)):
        np.testing.assert_allclose(np.array(compiled(q)), np.array(jac(q)), rtol=0, atol=1e-12)


def test_generated_c_compiles_with_strict_warnings(tmp_path: Path) -> None:
    """SX code and qrqp (MX, with CasADi's QP runtime) pass -Wall -Wextra -Werror."""
    source = codegen.generate_source([*planar_functions(), qp_function("qrqp")], "strict")
    c_file = tmp_path / "strict.c"
    c_file.write_text(source)
    done = subprocess.run(
        ["gcc", *STRICT_C, "-c", str(c_file), "-o", str(tmp_path / "strict.o")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize("plugin", ["qrqp", "daqp", "osqp"])
def test_qp_solvers_compile_and_link(plugin: str, tmp_path: Path) -> None:
    f = qp_function(plugin)
    before = codegen.compile_count()
    compiled = codegen.compile_function(f, cache_dir=tmp_path)
    command = codegen.compile_events()[before].command
    assert (f"-l{plugin}" in command) == (plugin in codegen.SOLVER_LIBRARIES)
    for g in np.random.default_rng(2).uniform(-1, 1, (5, 3)):
        got = np.array(compiled(g)).ravel()
        np.testing.assert_allclose(got, np.array(f(g)).ravel(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(got, kkt_solution(g), rtol=0, atol=1e-8)


def test_qpoases_cannot_be_generated(tmp_path: Path) -> None:
    before = codegen.compile_count()
    with pytest.raises(SolverError) as info:
        codegen.compile_function(qp_function("qpoases"), cache_dir=tmp_path)
    assert info.value.solver == "qpoases"
    assert "cannot be code-generated" in str(info.value)
    assert codegen.compile_count() == before


def test_gcc_failure_raises_with_its_message(tmp_path: Path) -> None:
    with pytest.raises(AnalyzerError, match="no-such-option-xyz") as info:
        codegen.compile_function(
            planar_functions()[0], cache_dir=tmp_path, flags=("-fno-such-option-xyz",)
        )
    assert "gcc failed" in str(info.value)
    assert list(tmp_path.iterdir()) == []  # no library, no leftover build folder


# --- exported packages -----------------------------------------------------------------


def make(folder: Path) -> None:
    """Build a package's example with its own Makefile (defaults: strict warnings)."""
    done = subprocess.run(["make", "-C", str(folder)], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stdout + done.stderr


def run_example(folder: Path, *args: float | str) -> dict[tuple[str, str], np.ndarray]:
    """Run ``example`` and parse its output into {(function, output): matrix}."""
    done = subprocess.run(
        [str(folder / "example"), *map(str, args)], capture_output=True, text=True, check=True
    )
    lines = done.stdout.splitlines()
    out: dict[tuple[str, str], np.ndarray] = {}
    while lines:
        function, output, rows, cols = lines.pop(0).split()
        values = [[float(x) for x in lines.pop(0).split()] for _ in range(int(rows))]
        out[function, output] = np.array(values).reshape(int(rows), int(cols))
    return out


def test_exported_package_builds_and_evaluates(tmp_path: Path) -> None:
    folder = c_package.export_c_package(
        planar_functions(),
        tmp_path / "pkg",
        package="planar2",
        description="A planar 2-link arm.",
        example_args={"q": [0.2, 0.3]},
    )
    names = {p.name for p in folder.iterdir()}
    assert {"planar2.c", "planar2.h", "Makefile", "main.c", "README.md"} <= names
    make(folder)
    q, dq = np.array([0.7, -1.2]), np.array([0.9, -0.4])
    for given_dq, want_dq in ((True, dq), (False, np.zeros(2))):
        args = [*q, "--", *dq] if given_dq else [*q]
        got = run_example(folder, *args)
        ref = planar_reference(q, want_dq)
        assert sorted(got) == sorted([("fk", "p"), ("jac_p", "J"), ("jdqd", "a"), ("jdqd", "D")])
        np.testing.assert_allclose(got["fk", "p"].ravel(), ref["p"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got["jac_p", "J"], ref["J"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got["jdqd", "a"].ravel(), ref["a"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got["jdqd", "D"], ref["D"], rtol=0, atol=0)
    run = subprocess.run(
        ["make", "-s", "-C", str(folder), "run"], capture_output=True, text=True, check=True
    )
    assert run.stdout.splitlines()[1] == f"{L1 * np.cos(0.2) + L2 * np.cos(0.5):.17g}"


@pytest.fixture(scope="module")
def planar_package(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The planar functions exported and built once for the command-line tests."""
    folder = c_package.export_c_package(
        planar_functions(), tmp_path_factory.mktemp("planar"), package="planar2", description=""
    )
    make(folder)
    return folder


@pytest.mark.parametrize(
    "args", [["0.1"], ["0.1", "0.2", "--", "1"], ["0.1", "x"], ["1", "2", "--", "3", "4", "--"]]
)
def test_example_rejects_a_bad_command_line(planar_package: Path, args: list[str]) -> None:
    done = subprocess.run(
        [str(planar_package / "example"), *args], capture_output=True, text=True, check=False
    )
    assert done.returncode == 2
    assert done.stdout == ""
    assert "usage" in done.stderr


def test_example_args_are_checked(tmp_path: Path) -> None:
    with pytest.raises(AnalyzerError, match="qq"):
        c_package.export_c_package(
            planar_functions(),
            tmp_path,
            package="p",
            description="",
            example_args={"qq": [0.0, 0.0]},
        )
    with pytest.raises(AnalyzerError, match="expected 2 numbers, got 3"):
        c_package.export_c_package(
            planar_functions(),
            tmp_path,
            package="p",
            description="",
            example_args={"dq": [0.0, 0.0, 1.0]},
        )


def test_exported_qp_package_links_daqp(tmp_path: Path) -> None:
    qp = qp_function("daqp")
    # prefix "qp" + CasADi's internal "daqp_work" == "qp_daqp" + "_work": refused
    with pytest.raises(AnalyzerError, match="clash"):
        c_package.export_c_package([qp], tmp_path, package="qp", description="")
    folder = c_package.export_c_package(
        [qp], tmp_path, package="qpkg", description="An equality-constrained QP."
    )
    assert "-ldaqp" in (folder / "Makefile").read_text()
    assert "solver memory" in (folder / "README.md").read_text()
    make(folder)
    g = np.array([0.3, -0.8, 0.1])
    got = run_example(folder, *g)["qp_daqp", "x"].ravel()
    np.testing.assert_allclose(got, kkt_solution(g), rtol=0, atol=1e-8)


def test_c_tag_gives_casadi_names() -> None:
    for frame in ("panda_link8", "tool-0", "a__b", "_ee_", "link.1"):
        tag = c_package.c_tag(frame)
        q = ca.SX.sym("q")
        ca.Function(f"fk_{tag}", [q], [q])  # CasADi raises on an invalid name
    assert c_package.c_tag("tool-0") == "tool_0"
    assert c_package.c_tag("panda_link8") == "panda_link8"


def test_resolve_robot_rejects_unknown_names(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="no_such_robot"):
        resolve_robot("no_such_robot")
    urdf = tmp_path / "r.urdf"
    urdf.write_text("<robot name='r'/>")
    assert resolve_robot(str(urdf)) == urdf.resolve()
    assert resolve_robot("planar3") == resolve_robot("robots/planar3.urdf")  # a shipped name
    assert resolve_robot("r.urdf", relative_to=tmp_path) == urdf.resolve()  # the case's folder


def test_concurrent_processes_share_one_library(cache: Path) -> None:
    """Two processes missing the cache at once both succeed and leave one library."""
    script = (
        "import sys; sys.path.insert(0, sys.argv[1])\n"
        "from test_codegen import planar_functions\n"
        "from analyzer import codegen\n"
        "f = codegen.compile_function(planar_functions()[1])\n"
        "print(float(f([0.3, -0.2])[1, 1]))\n"
    )
    env = dict(os.environ, **{codegen.CACHE_ENV: str(cache)})
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", script, str(Path(__file__).parent)],
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        for _ in range(2)
    ]
    outputs = [proc.communicate()[0] for proc in procs]
    assert [proc.returncode for proc in procs] == [0, 0]
    for out in outputs:
        assert float(out) == pytest.approx(L2 * np.cos(0.1), abs=1e-12)
    assert len(libraries(cache)) == 1
    assert [p for p in cache.iterdir() if p.name.startswith(".build-")] == []


# --- robot models against Pinocchio ----------------------------------------------------


def urdf_or_skip(robot: str) -> Path:
    """robots/<robot>.urdf (a shipped robot: a ModelError fails the test)."""
    return resolve_robot(robot)


def urdf_leaves(path: Path) -> set[str]:
    """Links that are no joint's parent, read from the URDF with ElementTree."""
    root = ET.parse(path).getroot()
    parents = {j.find("parent").get("link") for j in root.iter("joint")}
    return {link.get("name") for link in root.iter("link")} - parents


def pinocchio_reference(
    path: Path, frames: set[str], q: np.ndarray, dq: np.ndarray, *, floating: bool = False
) -> dict[str, np.ndarray]:
    """Every exported function's value from Pinocchio, by C function name."""
    if floating:
        model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    else:
        model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    zero = np.zeros(model.nv)
    pin.forwardKinematics(model, data, q, dq, zero)
    pin.updateFramePlacements(model, data)
    pin.computeJointJacobians(model, data, q)
    ref: dict[str, np.ndarray] = {}
    for frame in frames:
        fid = model.getFrameId(frame)
        tag = c_package.c_tag(frame)
        ref[f"fk_{tag}"] = data.oMf[fid].homogeneous
        ref[f"jac_{tag}"] = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        ref[f"jdqd_{tag}"] = np.concatenate([acc.linear, acc.angular])[:, None]
    M = pin.crba(model, data, q)
    ref["mass_matrix"] = np.triu(M) + np.triu(M, 1).T
    ref["bias_forces"] = pin.rnea(model, data, q, dq, zero)[:, None]
    ref["gravity"] = pin.computeGeneralizedGravity(model, data, q)[:, None]
    return ref


@pytest.mark.parametrize("robot", ["planar3", "panda"])
def test_model_package_matches_pinocchio(robot: str, tmp_path: Path) -> None:
    """`analyzer codegen ROBOT --out DIR` + make + ./example == Pinocchio (1e-9)."""
    path = urdf_or_skip(robot)
    out = tmp_path / robot
    assert export.codegen_main([robot, "--out", str(out)]) == 0
    make(out)
    frames = urdf_leaves(path)
    model = pin.buildModelFromUrdf(str(path))
    rng = np.random.default_rng(3)
    lower = np.maximum(model.lowerPositionLimit, -np.pi)
    upper = np.minimum(model.upperPositionLimit, np.pi)
    for _ in range(2):
        q = rng.uniform(lower, upper)
        dq = rng.uniform(-1.0, 1.0, model.nv)
        got = {function: value for (function, _), value in run_example(out, *q, "--", *dq).items()}
        ref = pinocchio_reference(path, frames, q, dq)
        assert sorted(got) == sorted(ref)
        for name, want in ref.items():
            np.testing.assert_allclose(got[name], want, rtol=0, atol=1e-9, err_msg=name)


def test_floating_model_package_matches_pinocchio(tmp_path: Path) -> None:
    """`analyzer codegen example-robot-data:solo12 --floating` + make + ./example == Pinocchio's
    free flyer (1e-9), at a random base pose (unit quaternion) and joint state."""
    robot = "example-robot-data:solo12"
    path = resolve_robot(robot)
    feet = ["FL_FOOT", "HR_FOOT"]
    out = tmp_path / "solo12"
    assert export.codegen_main([robot, "--floating", "--out", str(out), "--frames", *feet]) == 0
    make(out)
    model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    rng = np.random.default_rng(5)
    q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
    dq = rng.uniform(-1.0, 1.0, model.nv)
    got = {function: value for (function, _), value in run_example(out, *q, "--", *dq).items()}
    ref = pinocchio_reference(path, set(feet), q, dq, floating=True)
    assert sorted(got) == sorted(ref)
    for name, want in ref.items():
        np.testing.assert_allclose(got[name], want, rtol=0, atol=1e-9, err_msg=name)
    with pytest.raises(SystemExit):
        export.codegen_main(["joint_limit_hqp", "--floating", "--out", str(tmp_path / "x")])


def test_model_package_frames_option(tmp_path: Path) -> None:
    path = urdf_or_skip("planar3")
    assert export.codegen_main([str(path), "--out", str(tmp_path), "--frames", "link1"]) == 0
    header = (tmp_path / "planar3.h").read_text()
    for name in ("fk_link1", "jac_link1", "jdqd_link1", "mass_matrix", "bias_forces", "gravity"):
        assert f"int {name}(const casadi_real** arg" in header
    assert "fk_ee" not in header
    with pytest.raises(ModelError, match="nope"):
        export.codegen_main(["planar3", "--out", str(tmp_path / "x"), "--frames", "nope"])


def test_default_cache_dir(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(codegen.CACHE_ENV, str(tmp_path / "here"))
    assert codegen.default_cache_dir() == tmp_path / "here"
    monkeypatch.delenv(codegen.CACHE_ENV)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert codegen.default_cache_dir() == tmp_path / ".cache" / "analyzer"


def test_model_functions_compile_to_the_same_numbers(tmp_path: Path) -> None:
    """The runner's use: RobotModel Functions in one library, compiled == interpreted."""
    from analyzer.model import RobotModel

    model = RobotModel.from_urdf(urdf_or_skip("planar3"))
    functions = c_package.model_functions(model, ["ee"])
    compiled = codegen.compile_functions(functions, "planar3", cache_dir=tmp_path)
    rng = np.random.default_rng(4)
    for _ in range(10):
        q, dq = rng.uniform(-2, 2, model.nq), rng.uniform(-2, 2, model.nq)
        for f in functions:
            args = [q, dq][: f.n_in()]
            np.testing.assert_allclose(
                np.array(compiled[f.name()](*args)), np.array(f(*args)), rtol=0, atol=1e-12
            )


def example_robot_urdf(relative: str) -> Path:
    """A URDF of example-robot-data's robots folder (the wheel has no importable module)."""
    from importlib.metadata import distribution

    robots = distribution("example-robot-data").locate_file(
        "cmeel.prefix/share/example-robot-data/robots"
    )
    return Path(str(robots)) / relative


def test_floating_model_compiles_strict_and_matches(tmp_path: Path) -> None:
    """Solo12's free-flyer model (every kind of Function) passes strict gcc and, compiled
    into one library, gives the interpreted numbers (1e-12)."""
    from analyzer.model import RobotModel

    model = RobotModel.from_urdf(
        example_robot_urdf("solo_description/robots/solo12.urdf"), floating=True
    )
    functions = [
        *(
            f
            for frame in ("FL_FOOT", "HR_FOOT")
            for f in (
                model.frame_pose(frame),
                model.frame_jacobian(frame),
                model.frame_jdot_qdot(frame),
            )
        ),
        model.mass_matrix(),
        model.bias_forces(),
        model.gravity(),
        model.com(),
        model.com_jacobian(),
        model.integrate(),
        model.difference(),
    ]
    c_file = tmp_path / "quadruped.c"
    c_file.write_text(codegen.generate_source(functions, "quadruped"))
    done = subprocess.run(
        ["gcc", *STRICT_C, "-c", str(c_file), "-o", str(tmp_path / "quadruped.o")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    compiled = codegen.compile_functions(functions, "quadruped", cache_dir=tmp_path / "c")
    rng = np.random.default_rng(5)
    for angle in (0.0, 1e-5, 0.7, 4.0):  # base rotation of integrate: both branches, > pi
        quat = rng.normal(size=4)
        joints = rng.uniform(-2.0, 2.0, model.nv - 6)
        q = np.concatenate([rng.uniform(-1, 1, 3), quat / np.linalg.norm(quat), joints])
        q1 = np.concatenate(
            [rng.uniform(-1, 1, 3), np.roll(quat, 1) / np.linalg.norm(quat), joints]
        )
        v = rng.uniform(-2.0, 2.0, model.nv)
        v[3:6] *= angle / np.linalg.norm(v[3:6])
        inputs = {"q": q, "dq": v, "dt": 1.0, "q0": q, "q1": q1}
        for f in functions:
            args = [inputs[name] for name in f.name_in()]
            np.testing.assert_allclose(
                np.array(compiled[f.name()](*args)), np.array(f(*args)), rtol=0, atol=1e-12
            )
