"""C packages users embed in their own controllers: CasADi Functions written as C with a
header, a ``Makefile`` and an example ``main.c`` (:func:`export_c_package`), the robot-model
package (:func:`export_model_package`); ``analyzer codegen`` (:mod:`analyzer.export`) writes
them, and the controller-step packages through :func:`write_package`.

Generated code that calls the daqp or osqp QP solvers is linked against the libraries
shipped in the CasADi Python package (see :mod:`analyzer.codegen`); plugins without code
generation raise :class:`~analyzer.errors.SolverError` before anything is written.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from analyzer.codegen import (
    casadi_dir,
    check_functions,
    check_generatable,
    check_identifier,
    check_prefix,
    code_generator,
    solver_libraries,
)
from analyzer.errors import AnalyzerError, ModelError

_PLACEHOLDER = re.compile(r"@([A-Z][A-Z_]*)@")
_SOLVER_POOL = re.compile(r"static int casadi_f\d+_mem_counter")


def _render(template: str, **values: str) -> str:
    """Fill the ``@KEY@`` placeholders of ``analyzer/codegen_templates/<template>``."""
    text = resources.files("analyzer").joinpath("codegen_templates", template).read_text()
    needed = set(_PLACEHOLDER.findall(text))
    if needed != set(values):
        raise AnalyzerError(
            f"template {template}: expected values for {sorted(needed)}, got {sorted(values)}"
        )
    for key, value in values.items():
        text = text.replace(f"@{key}@", value)
    return text


def _input_segments(functions: Sequence[ca.Function]) -> tuple[tuple[str, int], ...]:
    """(name, nonzeros) of input k, for each k, taken from the first function having it."""
    n = max(f.n_in() for f in functions)
    first = [next(f for f in functions if f.n_in() > k) for k in range(n)]
    return tuple((f.name_in(k), f.nnz_in(k)) for k, f in enumerate(first))


def _example_argv(
    segments: Sequence[tuple[str, int]], example_args: Mapping[str, Sequence[float]] | None
) -> str:
    """The example's command line: segments up to the last one given, ``--`` separated.

    Inputs not in ``example_args`` are zeros; the first input is always written.
    """
    given = dict(example_args or {})
    names = [name for name, _ in segments]
    for key, values in given.items():
        if key not in names:
            raise AnalyzerError(f"example_args[{key!r}]: expected one of the inputs {names}")
        nnz = segments[names.index(key)][1]
        if len(values) != nnz:
            raise AnalyzerError(f"example_args[{key!r}]: expected {nnz} numbers, got {len(values)}")
    last = max([names.index(key) for key in given] + [0]) if segments else -1
    parts: list[str] = []
    for k, (name, nnz) in enumerate(segments[: last + 1]):
        parts += ["--"] * (k > 0) + [repr(float(v)) for v in given.get(name, [0.0] * nnz)]
    return " ".join(parts)


def _shape(sparsity: ca.Sparsity) -> str:
    """``rows x cols`` of a sparsity, with the nonzero count when not dense."""
    dense = "" if sparsity.is_dense() else f", {sparsity.nnz()} nonzeros"
    return f"{sparsity.size1()}x{sparsity.size2()}{dense}"


def _function_doc(f: ca.Function) -> str:
    """Markdown section on one function: its arguments in order, with shapes."""
    from analyzer.report.markdown import table

    rows = [
        (f"input `arg[{i}]`", f"`{f.name_in(i)}`", _shape(f.sparsity_in(i)))
        for i in range(f.n_in())
    ] + [
        (f"output `res[{i}]`", f"`{f.name_out(i)}`", _shape(f.sparsity_out(i)))
        for i in range(f.n_out())
    ]
    return f"### `{f.name()}`\n\n" + table(("slot", "name", "shape"), rows).rstrip("\n")


def _makefile_solver_flags(libraries: Sequence[str]) -> str:
    """Makefile lines for the solver libraries (empty if none)."""
    if not libraries:
        return ""
    return (
        f"# The generated code calls {', '.join(libraries)}: headers and shared libraries "
        "from the CasADi Python package.\n"
        f"CASADI_DIR ?= {casadi_dir()}\n"
        "CPPFLAGS += -I$(CASADI_DIR)/include\n"
        "LDFLAGS += -L$(CASADI_DIR) -Wl,-rpath,$(CASADI_DIR)\n"
        f"LDLIBS += {' '.join(f'-l{lib}' for lib in libraries)}\n"
    )


def _readme_solver_note(libraries: Sequence[str]) -> str:
    """README paragraph on the solver libraries (empty if none)."""
    if not libraries:
        return "The package needs nothing but a C99 compiler and libm.\n"
    names = ", ".join(f"lib{lib}.so" for lib in libraries)
    return (
        f"The code calls QP solvers: it links {names} and includes their headers from the "
        f"CasADi Python package folder, `CASADI_DIR ?= {casadi_dir()}` in the Makefile "
        "(override with `make CASADI_DIR=...`).\n"
    )


def _readme_thread_note(source: str) -> str:
    """README paragraph on the thread safety of this particular generated source."""
    if _SOLVER_POOL.search(source):
        return (
            "**This package contains solver memory.** Functions that call a QP solver keep "
            "its memory in static pools of `CASADI_MAX_NUM_THREADS` slots (default 1; "
            "compile with `-DCASADI_MAX_NUM_THREADS=N` for more), checked out inside each "
            "call without a lock. Do not call them from several threads at once: serialise "
            "the calls (e.g. one mutex around each call) or use one thread. A slot keeps "
            "solver state between calls, so a result may depend on the previous calls."
        )
    return (
        "All functions of this package are pure expression graphs without internal "
        "memory: `F_checkout()` returns 0 and the functions are reentrant, so threads may "
        "call them at the same time as long as each uses its own work arrays."
    )


def c_comment(text: str) -> str:
    """``text`` as the body lines of a C block comment (``*/`` defused)."""
    return "\n * ".join(text.replace("*/", "* /").splitlines() or [""])


def export_c_package(
    functions: Sequence[ca.Function],
    out_dir: Path,
    *,
    package: str,
    description: str,
    example_args: Mapping[str, Sequence[float]] | None = None,
) -> Path:
    """Write a self-contained C package for ``functions`` into ``out_dir``.

    Files: ``<package>.c`` / ``<package>.h`` (CasADi code generation with header),
    ``Makefile`` (``CC ?= gcc``, ``CFLAGS ?= -std=c99 -O2 -Wall -Wextra -Werror
    -Wno-unused-parameter``, builds ``example``; links daqp/osqp from the CasADi package
    folder when the code calls them), ``main.c`` and ``README.md``.

    ``example`` evaluates every function at inputs read from its command line,
    ``./example X0... [-- X1... [-- X2 ...]]``: segment k (split at ``--``) holds the
    nonzeros of input k of every function having an input k (column-major); segment 0 (the
    first input, e.g. q) is required, missing later segments are zeros (e.g. dq = 0). For
    each output it prints a line ``<function> <output> <rows> <cols>`` and then the dense
    matrix row by row, numbers separated by one space, ``%.17g``.

    Decision: the task text asks for a line ``name_output_rows_cols``; the fields are
    separated by single spaces instead of underscores, because function and output names
    contain underscores (``fk_ee``) and an underscore-joined line could not be parsed.

    Args:
        functions: CasADi Functions with distinct C-identifier names.
        out_dir: folder to write (created if missing; files are overwritten).
        package: C identifier naming the ``.c``/``.h`` files and the symbol prefix.
        description: one paragraph for the README and the ``main.c`` header comment.
        example_args: values by input name (e.g. ``{"q": [...]}``) for the example command
            line in the README and ``make run``; other inputs are zeros.

    Returns:
        ``out_dir``.

    Raises:
        SolverError: a plugin inside cannot be code-generated.
        AnalyzerError: bad names, or ``example_args`` naming an unknown input or with a
            wrong number of values.
    """
    check_identifier(package, "package")
    functions = check_functions(functions, f"package {package!r}")
    check_prefix(package, functions)
    example = _example_argv(_input_segments(functions), example_args)
    return write_package(
        functions,
        Path(out_dir),
        package,
        description,
        main_template="main.c",
        readme_template="README.md",
        entry_macro="EX_ENTRY",
        example_args=example,
    )


def write_package(
    functions: Sequence[ca.Function],
    out_dir: Path,
    package: str,
    description: str,
    *,
    main_template: str,
    readme_template: str,
    entry_macro: str,
    example_args: str,
    extra_files: Mapping[str, str] | None = None,
) -> Path:
    """Generate the C of ``functions`` into ``out_dir`` and write main.c, Makefile, README.

    Shared by the model packages and the controller-step packages; ``extra_files`` are
    written beside them. Raises like :func:`check_generatable` before writing the rest.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    code_generator(functions, package, with_header=True).generate(f"{out_dir}{os.sep}")
    source = (out_dir / f"{package}.c").read_text()
    check_generatable(source)
    libraries = solver_libraries(source)
    table = "\n".join(f"    {entry_macro}({f.name()})," for f in functions)
    files = {
        **(extra_files or {}),
        "main.c": _render(
            main_template,
            PACKAGE=package,
            DESCRIPTION=c_comment(description),
            FUNCTION_TABLE=table,
        ),
        "Makefile": _render(
            "Makefile",
            PACKAGE=package,
            SOLVER_FLAGS=_makefile_solver_flags(libraries),
            EXAMPLE_ARGS=example_args,
        ),
        "README.md": _render(
            readme_template,
            PACKAGE=package,
            DESCRIPTION=description,
            CASADI_VERSION=ca.__version__,
            EXAMPLE_ARGS=example_args,
            SOLVER_NOTE=_readme_solver_note(libraries),
            FUNCTION_DOCS="\n\n".join(_function_doc(f) for f in functions),
            THREAD_NOTE=_readme_thread_note(source),
        ),
    }
    for file_name, text in files.items():
        (out_dir / file_name).write_text(text)
    return out_dir


# --- robot model packages --------------------------------------------------------------


def _renamed(f: ca.Function, name: str) -> ca.Function:
    """``f`` under another name, same inputs and outputs (SX stays SX, else MX)."""
    sym = ca.SX if f.is_a("SXFunction") else ca.MX
    args = [sym.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    return ca.Function(name, args, f.call(args), f.name_in(), f.name_out())


def c_tag(name: str) -> str:
    """A frame/robot name made usable inside a CasADi/C function name.

    Characters other than letters, digits and ``_`` become ``_``; runs of ``_`` collapse
    (CasADi rejects consecutive underscores in Function names) and leading/trailing ``_``
    are dropped. ``'panda_link8'`` stays, ``'tool-0'`` becomes ``'tool_0'``.
    """
    return re.sub(r"_+", "_", re.sub(r"\W", "_", name, flags=re.ASCII)).strip("_")


def leaf_frames(model: Any) -> tuple[str, ...]:
    """Frames of ``model`` that are leaves of its URDF tree (links without child joints),
    in the order of ``model.frame_names`` (:attr:`analyzer.model.RobotModel.leaf_frame_names`)."""
    return tuple(model.leaf_frame_names)


def model_functions(model: Any, frames: Sequence[str]) -> tuple[ca.Function, ...]:
    """The model's Functions under C-friendly names, in package order.

    Per frame F (name through :func:`c_tag`): ``fk_F`` (q → 4x4 pose), ``jac_F`` (q →
    6 x nq [linear; angular] LOCAL_WORLD_ALIGNED) and ``jdqd_F`` ((q, dq) → 6, J̇q̇); then
    ``mass_matrix`` (q), ``bias_forces`` (q, dq) and ``gravity`` (q).

    Raises:
        ModelError: two frames give the same C name, or (from the model) unknown frame.
    """
    tags = [c_tag(frame) for frame in frames]
    for frame, tag in zip(frames, tags, strict=True):
        if not tag or tags.count(tag) > 1:
            raise ModelError(
                getattr(model, "path", None),
                f"frame {frame!r}",
                f"a name that maps to a unique C name (got {tag!r} for frames {list(frames)})",
            )
    per_frame = (
        ("fk", model.frame_pose),
        ("jac", model.frame_jacobian),
        ("jdqd", model.frame_jdot_qdot),
    )
    functions = [
        _renamed(getter(frame), f"{prefix}_{tag}")
        for frame, tag in zip(frames, tags, strict=True)
        for prefix, getter in per_frame
    ]
    functions += [
        _renamed(model.mass_matrix(), "mass_matrix"),
        _renamed(model.bias_forces(), "bias_forces"),
        _renamed(model.gravity(), "gravity"),
    ]
    return tuple(functions)


def export_model_package(
    model: Any,
    out_dir: Path,
    frames: Sequence[str] | None = None,
    *,
    package: str | None = None,
) -> Path:
    """Export a robot model's kinematics and dynamics as a C package.

    Functions as in :func:`model_functions`, written by :func:`export_c_package`. The
    example command line (``make run``) uses q = 0 clipped into the joint limits (and the
    identity base pose of a floating model).

    Args:
        model: an ``analyzer.model.RobotModel``.
        out_dir: folder to write.
        frames: frames to export; default :func:`leaf_frames` (e.g. the end effector).
        package: C name of the package; default the robot name through :func:`c_tag`.

    Returns:
        ``out_dir``.

    Raises:
        ModelError: unknown frame or clashing C names.
        AnalyzerError: the package name is not a C identifier.
    """
    frames = leaf_frames(model) if frames is None else tuple(frames)
    functions = model_functions(model, frames)
    joints = np.clip(np.zeros(len(model.joint_names)), model.lower, model.upper)
    floating = bool(getattr(model, "floating", False))
    nv = int(getattr(model, "nv", model.nq))
    # a floating base: the identity pose (x y z, quaternion qx qy qz qw) before the joints
    base = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] if floating else []
    q0 = np.concatenate([base, joints])
    layout = (
        f"q = (x, y, z, qx, qy, qz, qw of the floating base, {', '.join(model.joint_names)}), "
        f"nq = {model.nq}; dq = (base linear and angular velocity in the base frame, joint "
        f"rates), nv = {nv}"
        if floating
        else f"q = ({', '.join(model.joint_names)}) in rad or m, nq = {model.nq}"
    )
    description = (
        f"Kinematics and dynamics of the robot {model.name!r} (URDF {Path(model.path).name}), "
        f"{layout}. "
        f"Frames: {', '.join(frames) or 'none'}. Poses are 4x4 homogeneous transforms in the "
        f"world frame; Jacobians are 6 x {nv}, rows [linear; angular], LOCAL_WORLD_ALIGNED "
        "(frame origin velocity and angular velocity, world axes); jdqd is J̇(q, dq) dq; "
        "bias_forces = C(q, dq) dq + g(q) (RNEA with zero acceleration); gravity −9.81 m/s² "
        "along world z."
    )
    return export_c_package(
        functions,
        out_dir,
        package=package or c_tag(model.name),
        description=description,
        example_args={functions[0].name_in(0): q0.tolist()},
    )
