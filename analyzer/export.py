"""Exported C packages: a robot's kinematics and dynamics, or a case's controller step.

``analyzer codegen ROBOT_OR_URDF_OR_CASE --out DIR`` (:func:`codegen_main`). The robot
package is :func:`analyzer.c_package.export_model_package`; the controller-step package of a
case (every stack shape of its schedule, task model included) is built here from the
open-loop walk of the schedule (:func:`analyzer.simulation.open_loop.open_loop`).
:mod:`analyzer.codegen` only turns CasADi Functions into C, libraries and packages.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from analyzer.c_package import c_comment, c_tag, export_model_package, write_package
from analyzer.codegen import check_functions, check_identifier, check_prefix
from analyzer.errors import SolverError
from analyzer.model.paths import EXAMPLE_ROBOT_DATA, known_robots, resolve_robot


def codegen_main(argv: list[str]) -> int:
    """The ``analyzer codegen ROBOT_OR_URDF_OR_CASE --out DIR [...]`` subcommand.

    For a robot (a URDF path or a name in ``robots/``) it writes the model package (see
    :func:`export_model_package`); for a case (a ``.toml`` path or a name in ``cases/``,
    see :func:`case_argument`) the package of its controller step (see
    :func:`export_step_package`). Prints the package folder.

    Args:
        argv: the arguments after ``codegen``.

    Returns:
        0 on success (argparse exits with 2 on a bad command line).

    Raises:
        ModelError: unknown robot or frame; CaseError: invalid case; SolverError: a
            solver without code generation; AnalyzerError: bad package name.
    """
    from analyzer.model import RobotModel  # imported here: the model room is heavy

    parser = argparse.ArgumentParser(
        prog="analyzer codegen",
        description="Export a robot's kinematics and dynamics, or a case's controller step "
        "(every stack shape of its schedule, task model included), as a C package "
        "(CasADi-generated C, header, Makefile, example main.c, README.md).",
    )
    parser.add_argument(
        "robot",
        metavar="ROBOT_OR_URDF_OR_CASE",
        help="URDF path or robot name, or case file (.toml) or case name",
    )
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument(
        "--frames", nargs="+", default=None, help="robot: frames to export (default: leaf frames)"
    )
    parser.add_argument(
        "--package", default=None, help="C name of the package (default: the robot/case name)"
    )
    parser.add_argument(
        "--solver", default="daqp", choices=STEP_SOLVERS, help="case: QP solver (default daqp)"
    )
    parser.add_argument(
        "--steps", type=int, default=None, help="case: control steps exported (default: all)"
    )
    parser.add_argument(
        "--floating",
        action="store_true",
        help="robot: a floating base (free flyer: q = base pose with quaternion xyzw, then the "
        "joints; dq = base twist in the base frame, then the joint rates)",
    )
    args = parser.parse_args(argv)
    case_file = case_argument(args.robot)
    if case_file is not None and args.floating:
        parser.error("--floating is for a robot; a case says its base in its 'base' key")
    if case_file is not None:
        from analyzer.case import load_case
        from analyzer.simulation.setup import prepare

        setup = prepare(load_case(case_file))
        out = export_step_package(
            setup, args.out, solver=args.solver, steps=args.steps, package=args.package
        )
    else:
        model = RobotModel.from_urdf(resolve_robot(args.robot), floating=args.floating)
        out = export_model_package(model, args.out, args.frames, package=args.package)
    print(out)
    return 0


STEP_SOLVERS: tuple[str, ...] = ("daqp", "qrqp")
"""QP plugins whose step functions generate C (qpOASES cannot be generated)."""


STEP_FILE_HEADER = 4
"""Doubles at the start of ``schedule.bin``: rows, row width, nq, number of parameters."""


def _c_array(values: Sequence[float]) -> str:
    """``{v0, v1, ...}`` with every double written exactly (``%.17g``)."""
    return "{" + ", ".join(f"{float(v):.17g}" for v in values) + "}" if len(values) else "{0}"


def _step_io_doc(loop: Any, setup: Any) -> str:
    """C comment lines documenting the inputs and outputs shared by every step function."""
    nq, level = setup.model.nq, setup.case.level
    joints = ", ".join(setup.model.joint_names)
    params, offset = [], 0
    for lay in setup.layouts:
        n = setup.tasks[lay.name].n_params
        if n:
            params.append(f"p[{offset}..{offset + n - 1}] task {lay.name!r}")
        offset += n
    dims = ", ".join(f"{lay.name} {lay.dims.stop - lay.dims.start}" for lay in setup.layouts)
    u = "dq (rad/s)" if level == "velocity" else "ddq (rad/s^2)"
    command = "u" if level != "torque" else "tau = M(q) u + h(q, dq) (N m)"
    return "\n".join(
        [
            "Inputs (every step function):",
            f"  arg[0] q        {nq}        joint positions ({joints}), rad or m",
            f"  arg[1] dq       {nq}        joint velocities",
            f"  arg[2] p        {offset:<8} task parameters [x_d; xdot_d; xddot_d] per task: "
            + ("; ".join(params) or "none"),
            "  arg[3] weights  n_w      the plan's weights (beta, then one activation h per",
            "                           partial state-driven task), listed per plan above",
            "Outputs:",
            f"  res[0] u            {nq}   the command variable {u}",
            f"  res[1] command      {nq}   {command}",
            f"  res[2] node_u       {nq}*n_qp  u of every QP in solve order, QP k at [k*{nq}, ...)",
            "  res[3] node_slack   each QP's least slack w of its own level's rows",
            "  res[4] output_slack slacks of the output cascade's rows at the command",
            f"  res[5] value        task values ({dims})",
            "  res[6] target       task targets (same layout)",
            "  res[7] error        task errors (same layout)",
            "  res[8] signal       activation signals of state-driven tasks (1 zero if none)",
            "No status output: CasADi conic calls have none and the generated code returns 0",
            "even when a QP fails (error_on_fail = false); check node_slack and finiteness.",
        ]
    )


def _step_case_header(loop: Any, setup: Any, package: str, solver: str) -> str:
    """The ``<package>_case.h`` text: sizes, held state, plans, table format, I/O docs."""
    plans = "\n".join(
        f" *   plan {i}: {s.function.name()} — {label}"
        for i, (s, label) in enumerate(zip(loop.steps, loop.labels, strict=True))
    )
    weights = "\n".join(
        f" *   {s.function.name()}: {', '.join(s.layout.weights) or 'none'}" for s in loop.steps
    )
    guard = f"{package.upper()}_CASE_H"
    width = 2 + loop.max_weights + loop.params.shape[1]
    return f"""/* Case data of the step package {package} (written by analyzer.codegen).
 *
 * Case {setup.case.name!r} ({setup.case.file}), level {setup.case.level}, QP solver {solver},
 * control period {loop.dt:g} s. Plans (stack shapes) met by the schedule open loop:
{plans}
 * Weights of each plan, in input order:
{weights}
 *
 * {c_comment(_step_io_doc(loop, setup))}
 *
 * schedule.bin: native-endian doubles. A header of STEP_FILE_HEADER numbers [rows, row
 * width, nq, number of parameters], then rows of STEP_ROW_WIDTH numbers
 * [repeat, plan, weights (STEP_N_WEIGHTS_MAX, zero-padded), p (STEP_N_PARAMS)]: run
 * `plan` on these inputs for `repeat` consecutive control steps.
 */
#ifndef {guard}
#define {guard}

#define STEP_NQ {setup.model.nq}
#define STEP_N_PARAMS {loop.params.shape[1]}
#define STEP_N_WEIGHTS_MAX {loop.max_weights}
#define STEP_N_PLANS {len(loop.steps)}
#define STEP_FILE_HEADER {STEP_FILE_HEADER}
#define STEP_ROW_WIDTH {width}
#define STEP_OUT_COMMAND 1
#define STEP_DT {loop.dt:.17g}

/* The held state (the case's [initial] q and dq). */
static const casadi_real step_q0[STEP_NQ] = {_c_array(loop.q)};
static const casadi_real step_dq0[STEP_NQ] = {_c_array(loop.dq)};
/* Number of QPs solved by each plan. */
static const int step_qps[STEP_N_PLANS] = {{{", ".join(str(s.layout.nodes) for s in loop.steps)}}};

#endif
"""


def write_schedule(rows: np.ndarray, nq: int, n_params: int, path: Path) -> Path:
    """Write the ``schedule.bin`` table (format in the case header) and return ``path``."""
    header = np.array([rows.shape[0], rows.shape[1], nq, n_params], dtype=np.float64)
    with open(path, "wb") as f:
        f.write(header.tobytes())
        f.write(np.ascontiguousarray(rows, dtype=np.float64).tobytes())
    return path


def export_step_package(
    setup: Any,
    out_dir: Path,
    *,
    solver: str = "daqp",
    steps: int | None = None,
    package: str | None = None,
) -> Path:
    """Export a case's controller step (every stack shape of its schedule) as a C package.

    The schedule is walked open-loop at the control rate with the state held at the
    initial q, dq (:func:`analyzer.simulation.open_loop.open_loop`); each distinct plan
    becomes one step function ``step_<i>(q, dq, p, weights)`` that evaluates the task
    model and every QP of the step
    (:class:`analyzer.controllers.hqp.compiled_step.StepFunction`). Files: ``<package>.c/.h``,
    ``<package>_case.h`` (sizes, held state, plans, input/output documentation),
    ``schedule.bin``, ``main.c`` (runs the schedule and times every call), ``Makefile``
    (``-Wall -Wextra -Werror -Wno-unused-parameter``), ``README.md``.

    Args:
        setup: a prepared HQP case (:func:`analyzer.simulation.prepare`).
        out_dir: folder to write (created if missing; files are overwritten).
        solver: ``daqp`` or ``qrqp``.
        steps: number of control steps of the exported schedule (default: the whole case).
        package: C name; default the case name through :func:`c_tag`.

    Returns:
        ``out_dir``.

    Raises:
        SolverError: ``solver`` cannot be code-generated, or a plan fails with it (checked
            in Python before anything is written,
            :func:`analyzer.simulation.open_loop.check_open_loop`).
        AnalyzerError: not an HQP case, a case with singular splits, or a bad name.
        CaseError: a floating-base case (its step package, with q of nq and dq, u of nv
            numbers, is not written yet; the model package is: ``analyzer codegen ROBOT
            --floating``).
    """
    from analyzer.simulation.open_loop import check_open_loop, open_loop, schedule_rows

    if setup.case.floating:
        raise setup.case.error(
            "base", "a fixed base for a step package (floating bases: not yet)", "floating"
        )
    if solver not in STEP_SOLVERS:
        raise SolverError(solver, f"cannot be code-generated; expected one of {list(STEP_SOLVERS)}")
    package = check_identifier(package or c_tag(setup.case.name), "package")
    loop = open_loop(setup, solver=solver, steps=steps)
    check_open_loop(setup, loop, solver)  # before writing anything
    functions = check_functions([s.function for s in loop.steps], f"package {package!r}")
    check_prefix(package, functions)
    description = (
        f"Controller step of the case {setup.case.name!r} ({setup.case.description}): "
        f"{len(loop.steps)} plan(s), QP solver {solver}, nq = {setup.model.nq}, "
        f"{setup.case.level} level, {len(loop.plan)} control steps of {loop.dt:g} s."
    )
    out_dir = write_package(
        functions,
        Path(out_dir),
        package,
        description,
        main_template="step_main.c",
        readme_template="step_README.md",
        entry_macro="ST_ENTRY",
        example_args="schedule.bin",
        extra_files={f"{package}_case.h": _step_case_header(loop, setup, package, solver)},
    )
    write_schedule(
        schedule_rows(loop), setup.model.nq, loop.params.shape[1], out_dir / "schedule.bin"
    )
    return out_dir


def case_argument(argument: str) -> Path | None:
    """The case file named by ``analyzer codegen``'s argument, or None for a robot.

    A ``.toml`` path is a case; an existing file or a robot name in ``robots/`` is a robot;
    otherwise a case name in ``cases/`` is a case.
    """
    from analyzer.case import resolve_case_path
    from analyzer.errors import CaseError

    path = Path(argument).expanduser()
    if path.suffix == ".toml":
        return path
    if path.is_file() or argument in known_robots() or argument.startswith(EXAMPLE_ROBOT_DATA):
        return None
    try:
        return resolve_case_path(argument)
    except CaseError:
        return None
