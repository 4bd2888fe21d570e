"""A CasADi Function called through the buffer API into preallocated numpy arrays."""

from __future__ import annotations

import casadi as ca
import numpy as np


class CompiledEvaluator:
    """A CasADi Function called through the buffer API into preallocated numpy arrays.

    The buffer API costs about 1 µs per call instead of about 25 µs for a call with numpy
    arguments (see the CasADi notes). Dense outputs are stored column-major by CasADi, so
    each output array is allocated transposed and exposed as a (rows, cols) view.
    """

    def __init__(self, f: ca.Function) -> None:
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


def compile_for_run(f: ca.Function, codegen: bool) -> ca.Function:
    """``f`` as generated, compiled C (cached) when ``codegen``, else ``f`` itself."""
    from analyzer.codegen import maybe_compile

    return maybe_compile(f, codegen)
