"""CasADi Functions → generated C → gcc → ``casadi.external``, cached; exported C packages.

Two uses:

* **Speed inside the analyzer.** :func:`compile_function` / :func:`compile_functions`
  generate C for CasADi Functions, compile it into a shared library with gcc
  (``-shared -fPIC`` plus ``-O1`` by default: for SX code it runs as fast as ``-O3`` and
  compiles faster, see ``shared/notes/casadi-3.8-measurements.md`` Q2) and load it back
  with ``casadi.external``. The library is cached under a content hash, so a second run,
  even in a new process, does not call gcc again. The runner goes through
  :class:`CodegenSettings` / :func:`maybe_compile`; the CLI flag ``--no-codegen`` maps to
  ``enabled=False`` and runs the interpreted Functions, which give the same numbers
  (tested to 1e-12).
* **C for the robot.** :func:`export_c_package` writes a self-contained folder (CasADi
  C + header, ``Makefile``, example ``main.c``, ``README.md``); :func:`export_model_package`
  does it for a robot model, and :func:`codegen_main` is the ``analyzer codegen``
  subcommand.

Generated code that calls the daqp or osqp QP solvers is linked against the libraries
shipped in the CasADi Python package (an unlinked library would kill Python when loaded;
``-Wl,--no-undefined`` turns any missed dependency into a gcc error instead). Plugins
without code generation (qpOASES, proxqp, SuperSCS: CasADi writes ``#error`` into the C)
raise :class:`~analyzer.errors.SolverError` before gcc runs.
"""

from __future__ import annotations

import hashlib
import os
import re
import subprocess
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from analyzer.errors import AnalyzerError, ModelError, SolverError

DEFAULT_FLAGS: tuple[str, ...] = ("-O1",)
"""Optimisation flags of :func:`compile_function` (``-O1``: see the module docstring)."""

COMPILER = "gcc"
CACHE_ENV = "ANALYZER_CACHE_DIR"
"""Environment variable naming the cache folder (default ``~/.cache/analyzer``)."""

SOLVER_LIBRARIES: tuple[str, ...] = ("daqp", "osqp")
"""QP solvers whose generated code links a library from the CasADi package folder."""

REPO_ROOT = Path(__file__).resolve().parent.parent
"""The repository root (parent of the ``analyzer`` package); robots live in ``robots/``."""

_CACHE_FORMAT = "analyzer-codegen-1"  # bump to invalidate every cached library
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_NOT_GENERATABLE = re.compile(r"#error\s+Code generation not supported for (\w+?)Interface")
_SOLVER_POOL = re.compile(r"static int casadi_f\d+_mem_counter")
_PLACEHOLDER = re.compile(r"@([A-Z][A-Z_]*)@")
_SOURCE, _OUTPUT = "<source.c>", "<library.so>"  # placeholders in the hashed command
_STDERR_LINES = 20  # lines of gcc's stderr quoted in an AnalyzerError


@dataclass(frozen=True)
class CompileEvent:
    """One gcc invocation made by this process (cache misses only).

    Attributes:
        library: path of the shared library written into the cache.
        digest: the sha256 cache key (hex).
        command: the gcc command line that was run.
        seconds: wall time of the gcc call in s.
    """

    library: Path
    digest: str
    command: tuple[str, ...]
    seconds: float


_EVENTS: list[CompileEvent] = []


def compile_events() -> tuple[CompileEvent, ...]:
    """Every gcc invocation of this process so far, oldest first."""
    return tuple(_EVENTS)


def compile_count() -> int:
    """Number of gcc invocations of this process so far (cache hits do not count)."""
    return len(_EVENTS)


def casadi_dir() -> Path:
    """The CasADi Python package folder (holds ``libdaqp.so``, ``libosqp.so``, ``include/``)."""
    return Path(ca.GlobalOptions.getCasadiPath())


def default_cache_dir() -> Path:
    """``$ANALYZER_CACHE_DIR`` if set and not empty, else ``~/.cache/analyzer``."""
    env = os.environ.get(CACHE_ENV)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "analyzer"


def check_identifier(name: str, what: str) -> str:
    """Return ``name`` if it is a C identifier, else raise AnalyzerError naming ``what``."""
    if not isinstance(name, str) or not _IDENTIFIER.match(name):
        raise AnalyzerError(f"{what} {name!r}: expected a C identifier ([A-Za-z_][A-Za-z0-9_]*)")
    return name


def check_functions(functions: Sequence[ca.Function], what: str) -> tuple[ca.Function, ...]:
    """The functions as a tuple; raise AnalyzerError if empty or names repeat."""
    functions = tuple(functions)
    if not functions:
        raise AnalyzerError(f"{what}: expected at least one casadi.Function, got none")
    names = [f.name() for f in functions]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise AnalyzerError(f"{what}: expected distinct function names, repeated {repeated}")
    return functions


def check_prefix(prefix: str, functions: Sequence[ca.Function]) -> None:
    """Raise AnalyzerError if the symbol prefix can clash with a function's symbols.

    CasADi names the file's internal symbols ``<prefix>_<id>`` (e.g. ``qp_daqp_work`` for
    prefix ``qp``) and each function's API ``<f>`` and ``<f>_<suffix>`` (e.g.
    ``qp_daqp_work`` for function ``qp_daqp``). Two such names can be equal only if
    ``prefix == f`` or one of them starts with the other plus ``_``; that is refused.
    """
    for f in functions:
        name = f.name()
        if name == prefix or name.startswith(f"{prefix}_") or prefix.startswith(f"{name}_"):
            raise AnalyzerError(
                f"package/library name {prefix!r}: expected a name that is not the function "
                f"name {name!r} and not a prefix of it or vice versa (C symbols would clash)"
            )


def _code_generator(
    functions: Sequence[ca.Function], name: str, *, with_header: bool
) -> ca.CodeGenerator:
    """A CasADi CodeGenerator named ``name`` (the prefix of its internal symbols)."""
    generator = ca.CodeGenerator(name, {"with_header": with_header})
    for f in functions:
        generator.add(f)
    return generator


def generate_source(functions: Sequence[ca.Function], name: str) -> str:
    """The C source CasADi generates for ``functions`` in one translation unit.

    Args:
        functions: CasADi Functions with distinct names.
        name: C identifier used as the prefix of the file's internal symbols.

    Returns:
        The C99 source text (no header).

    Raises:
        AnalyzerError: ``name`` is not a C identifier or clashes with a function name
            (see :func:`check_prefix`), or no/duplicate functions.
    """
    check_identifier(name, "library name")
    functions = check_functions(functions, f"library {name!r}")
    check_prefix(name, functions)
    return _code_generator(functions, name, with_header=False).dump()


def solver_libraries(source: str) -> tuple[str, ...]:
    """The QP-solver libraries (of :data:`SOLVER_LIBRARIES`) the generated C includes."""
    return tuple(lib for lib in SOLVER_LIBRARIES if re.search(rf"#include\s*[<\"]{lib}/", source))


def check_generatable(source: str) -> None:
    """Raise SolverError if CasADi marked a plugin as not code-generatable in ``source``.

    CasADi only prints a warning when asked to generate e.g. a qpOASES conic and writes
    ``#error Code generation not supported for QpoasesInterface`` into the C; the plugin
    name is the lower-cased class name without ``Interface``.
    """
    match = _NOT_GENERATABLE.search(source)
    if match:
        raise SolverError(match.group(1).lower(), "cannot be code-generated")


def _link_flags(libraries: Sequence[str]) -> tuple[str, ...]:
    """gcc flags linking ``libraries`` from the CasADi package folder (with an rpath)."""
    if not libraries:
        return ()
    where = casadi_dir()
    return (f"-L{where}", f"-Wl,-rpath,{where}", *(f"-l{lib}" for lib in libraries))


def _compile_command(flags: Sequence[str], libraries: Sequence[str]) -> tuple[str, ...]:
    """The gcc command with :data:`_SOURCE` / :data:`_OUTPUT` placeholders (it is hashed)."""
    return (
        COMPILER,
        *flags,
        "-shared",
        "-fPIC",
        f"-I{casadi_dir() / 'include'}",
        _SOURCE,
        "-o",
        _OUTPUT,
        "-Wl,--no-undefined",
        *_link_flags(libraries),
        "-lm",
    )


def cache_key(source: str, command: Sequence[str]) -> str:
    """sha256 (hex) of the generated C, the compiler command and the CasADi version."""
    digest = hashlib.sha256()
    for part in (_CACHE_FORMAT, ca.__version__, *command):
        digest.update(part.encode() + b"\0")
    digest.update(source.encode())
    return digest.hexdigest()


def _run_compiler(command: Sequence[str], what: str) -> None:
    """Run gcc; raise AnalyzerError with the first lines of its stderr on failure."""
    try:
        done = subprocess.run(command, capture_output=True, text=True, check=False)
    except OSError as exc:
        raise AnalyzerError(f"{what}: could not run {command[0]!r}: {exc}") from exc
    if done.returncode != 0:
        lines = (done.stderr or done.stdout).strip().splitlines()[:_STDERR_LINES]
        message = "\n".join(lines)
        raise AnalyzerError(f"{what}: {command[0]} failed (exit {done.returncode}):\n{message}")


def _build_library(source: str, name: str, cache_dir: Path, flags: tuple[str, ...]) -> Path:
    """Path of the cached shared library for ``source``, compiling it on a cache miss.

    The library is ``<cache_dir>/<name>-<sha256>.so`` (its C source sits next to it as
    ``.c``). gcc writes into a private temporary folder inside ``cache_dir`` and the files
    are moved in place with ``os.replace`` (atomic on one file system), ``.c`` first and
    ``.so`` last, so a process never sees a half-written library: two processes missing
    the cache at once both compile and the last rename wins with identical content.
    """
    check_generatable(source)
    command = _compile_command(flags, solver_libraries(source))
    digest = cache_key(source, command)
    library = cache_dir / f"{name}-{digest}.so"
    if library.is_file():
        return library
    cache_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=cache_dir, prefix=".build-") as tmp:
        c_file, so_file = Path(tmp) / f"{name}.c", Path(tmp) / f"{name}.so"
        c_file.write_text(source)
        concrete = tuple(
            {_SOURCE: str(c_file), _OUTPUT: str(so_file)}.get(part, part) for part in command
        )
        start = time.perf_counter()
        _run_compiler(concrete, f"library {name!r}")
        seconds = time.perf_counter() - start
        os.replace(c_file, library.with_suffix(".c"))
        os.replace(so_file, library)
    _EVENTS.append(CompileEvent(library, digest, concrete, seconds))
    return library


def compile_functions(
    functions: Sequence[ca.Function],
    name: str,
    *,
    cache_dir: Path | None = None,
    flags: tuple[str, ...] = DEFAULT_FLAGS,
) -> dict[str, ca.Function]:
    """Compile several Functions into ONE shared library (one gcc call) and load them.

    Args:
        functions: CasADi Functions (SX, or MX calling code-generatable plugins) with
            distinct names.
        name: C identifier naming the library file (its symbol prefix is ``lib<name>``).
        cache_dir: cache folder; default :func:`default_cache_dir`.
        flags: extra gcc flags (part of the cache key).

    Returns:
        The compiled Functions (``casadi.external``) by name, same inputs/outputs.

    Raises:
        SolverError: a plugin inside cannot be code-generated (e.g. qpoases).
        AnalyzerError: bad names, or gcc failed (message holds gcc's first stderr lines).
    """
    check_identifier(name, "library name")
    functions = tuple(functions)
    source = generate_source(functions, f"lib{name}")  # prefix: see check_prefix
    library = _build_library(
        source, name, Path(cache_dir) if cache_dir else default_cache_dir(), tuple(flags)
    )
    return {f.name(): ca.external(f.name(), str(library)) for f in functions}


def compile_function(
    f: ca.Function, *, cache_dir: Path | None = None, flags: tuple[str, ...] = DEFAULT_FLAGS
) -> ca.Function:
    """Compile one Function with gcc and load it back (cached); see :func:`compile_functions`.

    The library is named after the function.
    """
    return compile_functions([f], f.name(), cache_dir=cache_dir, flags=flags)[f.name()]


def maybe_compile(
    f: ca.Function,
    enabled: bool = True,
    *,
    cache_dir: Path | None = None,
    flags: tuple[str, ...] = DEFAULT_FLAGS,
) -> ca.Function:
    """``compile_function(f)`` if ``enabled``, else ``f`` itself (interpreted).

    The CLI's ``--no-codegen`` maps to ``enabled=False``; both give the same numbers
    (compiled vs interpreted agree to 1e-12, see tests/test_codegen.py).
    """
    return compile_function(f, cache_dir=cache_dir, flags=flags) if enabled else f


@dataclass(frozen=True)
class CodegenSettings:
    """How the runner turns its CasADi Functions into callables.

    Attributes:
        enabled: compile with gcc (True) or keep the interpreted Functions (False, the
            CLI's ``--no-codegen``); both give the same numbers.
        cache_dir: cache folder; None = :func:`default_cache_dir`.
        flags: gcc flags.
    """

    enabled: bool = True
    cache_dir: Path | None = None
    flags: tuple[str, ...] = DEFAULT_FLAGS

    def apply(self, f: ca.Function) -> ca.Function:
        """The Function to call: compiled if ``enabled``, else ``f`` unchanged."""
        return maybe_compile(f, self.enabled, cache_dir=self.cache_dir, flags=self.flags)


# --- exported C packages ---------------------------------------------------------------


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
    rows = [
        f"| input `arg[{i}]` | `{f.name_in(i)}` | {_shape(f.sparsity_in(i))} |"
        for i in range(f.n_in())
    ] + [
        f"| output `res[{i}]` | `{f.name_out(i)}` | {_shape(f.sparsity_out(i))} |"
        for i in range(f.n_out())
    ]
    return "\n".join([f"### `{f.name()}`", "", "| slot | name | shape |", "|---|---|---|", *rows])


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
    _code_generator(functions, package, with_header=True).generate(f"{out_dir}{os.sep}")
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
    example command line (``make run``) uses q = 0 clipped into the joint limits.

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
    q0 = np.clip(np.zeros(model.nq), model.lower, model.upper)
    description = (
        f"Kinematics and dynamics of the robot {model.name!r} (URDF {Path(model.path).name}), "
        f"nq = {model.nq}, q = ({', '.join(model.joint_names)}) in rad or m. "
        f"Frames: {', '.join(frames) or 'none'}. Poses are 4x4 homogeneous transforms in the "
        "world frame; Jacobians are 6 x nq, rows [linear; angular], LOCAL_WORLD_ALIGNED "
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


def resolve_robot(robot: str) -> Path:
    """A URDF path, or a robot name resolved to ``<repo>/robots/<name>.urdf``.

    Raises:
        ModelError: neither an existing file nor a known robot name.
    """
    path = Path(robot).expanduser()
    if path.is_file():
        return path
    named = REPO_ROOT / "robots" / f"{robot}.urdf"
    if named.is_file():
        return named
    known = sorted(p.stem for p in (REPO_ROOT / "robots").glob("*.urdf"))
    raise ModelError(robot, "robot", f"an existing URDF file or one of the robots {known}")
