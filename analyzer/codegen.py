"""CasADi Functions → generated C → gcc → ``casadi.external``, cached by content.

Two uses:

* **Speed inside the analyzer.** :func:`compile_function` / :func:`compile_functions`
  generate C for CasADi Functions, compile it into a shared library with gcc
  (``-shared -fPIC`` plus ``-O1`` by default: measured with CasADi 3.8.2 on a 2-core VM
  for a generated model Function, ``-O1`` compiles in 2.5-3.2 s and runs a call in 32 µs,
  as fast as ``-O3 -march=native`` (3.5-4.2 s, 32 µs) and ``-O2`` (4.0-4.1 s, 33 µs), while
  ``-O0`` compiles in 0.5 s but runs at 51 µs) and load it back
  with ``casadi.external``. The library is cached under a content hash, so a second run,
  even in a new process, does not call gcc again. The runner goes through
  :class:`CodegenSettings` / :func:`maybe_compile`; the CLI flag ``--no-codegen`` maps to
  ``enabled=False`` and runs the interpreted Functions, which give the same numbers
  (tested to 1e-12). :class:`CompiledEvaluator` calls a Function (compiled or not)
  through CasADi's buffer API, as the run loop does every step (measured with CasADi
  3.8.2: 1.2 µs for a forward-kinematics Function against 28 µs called with numpy).
* **C for the robot** (the packages users embed) is written by :mod:`analyzer.c_package`
  from the same generated C; ``analyzer codegen`` is :mod:`analyzer.export`.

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
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from analyzer.errors import AnalyzerError, SolverError

DEFAULT_FLAGS: tuple[str, ...] = ("-O1",)
"""Optimisation flags of :func:`compile_function` (``-O1``: see the module docstring)."""

COMPILER = "gcc"
CACHE_ENV = "ANALYZER_CACHE_DIR"
"""Environment variable naming the cache folder (default ``~/.cache/analyzer``)."""

SOLVER_LIBRARIES: tuple[str, ...] = ("daqp", "osqp")
"""QP solvers whose generated code links a library from the CasADi package folder."""

_CACHE_FORMAT = "analyzer-codegen-1"  # bump to invalidate every cached library
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_NOT_GENERATABLE = re.compile(r"#error\s+Code generation not supported for (\w+?)Interface")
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


def code_generator(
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
    return code_generator(functions, name, with_header=False).dump()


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


class CompiledEvaluator:
    """A CasADi Function called through the buffer API into preallocated numpy arrays.

    The buffer API costs about 1 µs per call instead of about 25 µs for a call with numpy
    arguments (module docstring). Dense outputs are stored column-major by CasADi, so
    each output array is allocated transposed and exposed as a (rows, cols) view.

    Every input and output must be dense (``ca.densify`` it): the buffer holds only the
    structural nonzeros, so a sparse one would be read in the wrong places (a 4x4 pose
    with structural zeros came back scrambled).

    Raises:
        AnalyzerError: a sparse input or output, naming it.
    """

    def __init__(self, f: ca.Function) -> None:
        for kind, n, sparsity, name in (
            ("input", f.n_in(), f.sparsity_in, f.name_in),
            ("output", f.n_out(), f.sparsity_out, f.name_out),
        ):
            for i in range(n):
                if not sparsity(i).is_dense():
                    raise AnalyzerError(
                        f"{f.name()}: {kind} {name(i)!r} must be dense for the buffer API "
                        f"(ca.densify), got {sparsity(i).nnz()} nonzeros of "
                        f"{sparsity(i).numel()}"
                    )
        self.function = f
        self._buf, self._eval = f.buffer()  # keep _buf alive: f_eval segfaults without it
        self.inputs = [np.zeros(f.size_in(i)[0] * f.size_in(i)[1]) for i in range(f.n_in())]
        self._raw_out = []
        self.outputs = []
        for i in range(f.n_out()):
            r, c = f.size_out(i)
            raw = np.zeros((c, r))
            self._raw_out.append(raw)
            self.outputs.append(raw.T if c > 1 else raw.reshape(r))
        for i, a in enumerate(self.inputs):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self._raw_out):
            self._buf.set_res(i, memoryview(a))

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        """Evaluate; returns the (reused) output arrays."""
        for dst, src in zip(self.inputs, args, strict=True):
            if isinstance(src, np.ndarray) and src.ndim == 1:
                dst[:] = src  # a vector: one copy
            else:
                dst[:] = np.ravel(src, order="F")  # matrices column-major, lists, DM
        self._eval()
        return self.outputs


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
