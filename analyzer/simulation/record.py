"""The columnar record of a run: every logged number of every step, in preallocated arrays.

The run loop stores each step into row k of the arrays (no per-step Python objects but
the status text and a reference to the stack), writes the MCAP from the record in
batches, and computes the metrics and figures from :meth:`RunRecord.run_data`, the same
:class:`analyzer.log.RunData` that :func:`analyzer.log.read_run` builds from the file, so
``analyzer report run.mcap`` and ``metrics.json`` agree by construction (and by test).

Memory: about 8 (nq + 2 nv + 2 + sum over tasks of (3 d + 5)) bytes per step, allocated once
for the whole run (a 7-joint case with three tasks of 6, 1 and 7 numbers: about 650 bytes
per step), plus two references per step (status text, stack).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from analyzer.log.contacts import ContactSeries
from analyzer.log.reader import LoggedEvent, RunData, TaskSeries, logged_joint_names
from analyzer.metrics.violation import violated_levels
from analyzer.stack import Stack


def _first_rows(series: TaskSeries, k: int) -> TaskSeries:
    """The first ``k`` rows of every array of ``series`` (views, no copy)."""
    return TaskSeries(*(getattr(series, f.name)[:k] for f in fields(TaskSeries)))


class RunRecord:
    """Preallocated arrays of a run of at most ``capacity`` steps.

    Task numbers sit in shared arrays so that the loop stores a whole step with a few
    assignments: ``values``, ``targets``, ``errors`` are (capacity, D) with task i in the
    columns ``dims[i]``; ``levels``, ``activations``, ``error_norms``, ``residuals``,
    ``truncated`` are (capacity, T) with task i in column i (NaN = not provided).

    Args:
        capacity: the number of steps of the run (``case.steps + 1``).
        nq: length of q (joints, plus the 7 base coordinates of a floating base).
        tasks: (name, dimension) of every logged task, in log order.
        level: the control level (logged in every state message).
        nv: length of dq (default ``nq``: a fixed base).
        nu: length of the logged command (default ``nv``; the actuated joints' τ at the
            torque level on a floating base).
        contacts: (name, 3 or 6) of every contact task, case order: force columns,
            frame positions (``contact_position``, (capacity, contacts, 3), world, m) and
            the centre of mass (``com``, (capacity, 3), world, m)
            (:mod:`analyzer.simulation.contact_columns`, ``/analyzer/contacts``).
    """

    def __init__(
        self,
        capacity: int,
        nq: int,
        tasks: Sequence[tuple[str, int]],
        level: str,
        nv: int | None = None,
        nu: int | None = None,
        contacts: Sequence[tuple[str, int]] = (),
    ) -> None:
        nv = nq if nv is None else int(nv)
        nu = nv if nu is None else int(nu)
        self.capacity, self.level = int(capacity), str(level)
        self.k = 0  # steps stored
        self.t = np.full(capacity, np.nan)
        self.ns = [0] * capacity  # log time in ns (Python ints for the writer)
        self.q = np.full((capacity, nq), np.nan)
        self.dq = np.full((capacity, nv), np.nan)
        self.command = np.full((capacity, nu), np.nan)
        self.step_time_s = np.full(capacity, np.nan)
        self.qp_count = np.zeros(capacity, dtype=int)
        self.found = np.zeros(capacity, dtype=bool)
        self.first_call = np.zeros(capacity, dtype=bool)
        self.qp_retries = np.zeros(capacity, dtype=int)
        self.status: list[str] = [""] * capacity
        self.stacks: list[Stack] = [()] * capacity
        self.stack_lists: list[list[list[str]]] = [[]] * capacity
        dims, start = [], 0
        for _, d in tasks:
            dims.append(slice(start, start + d))
            start += d
        self.names = tuple(n for n, _ in tasks)
        self.dims = tuple(dims)
        n = len(self.names)
        self.values = np.full((capacity, start), np.nan)
        self.targets = np.full((capacity, start), np.nan)
        self.errors = np.full((capacity, start), np.nan)
        self.levels = np.full((capacity, n), -1, dtype=int)
        self.activations = np.full((capacity, n), np.nan)
        self.error_norms = np.full((capacity, n), np.nan)
        self.residuals = np.full((capacity, n), np.nan)
        self.truncated = np.full((capacity, n), np.nan)
        self.tasks = {
            name: TaskSeries(
                self.levels[:, i],
                self.activations[:, i],
                self.values[:, d],
                self.targets[:, d],
                self.errors[:, d],
                self.error_norms[:, i],
                self.residuals[:, i],
                self.truncated[:, i],
            )
            for i, (name, d) in enumerate(zip(self.names, self.dims, strict=True))
        }
        self.contact_names = tuple(n for n, _ in contacts)
        ends = np.cumsum([0, *(d for _, d in contacts)])
        self.contact_dims = tuple(slice(int(a), int(b)) for a, b in itertools.pairwise(ends))
        nc = len(self.contact_names)
        self.forces = np.full((capacity, int(ends[-1])), np.nan)
        self.contact_active = np.zeros((capacity, nc), dtype=bool)
        self.contact_activation = np.full((capacity, nc), np.nan)
        self.friction_margin = np.full((capacity, nc), np.nan)
        self.dynamics_residual = np.full(capacity, np.nan)
        self.contact_position = np.full((capacity, nc, 3), np.nan)
        self.com = np.full((capacity, 3), np.nan)
        self.events: list[LoggedEvent] = []
        self._stack_lists: dict[Stack, list[list[str]]] = {}

    def store_step(
        self,
        k: int,
        t: float,
        ns: int,
        q: np.ndarray,
        dq: np.ndarray,
        command: np.ndarray,
        stack: Stack,
    ) -> None:
        """Row k: time, state, the logged command and the nominal stack."""
        self.t[k] = t
        self.ns[k] = ns
        self.q[k] = q
        self.dq[k] = dq
        self.command[k] = command
        self.stacks[k] = stack
        lists = self._stack_lists.get(stack)
        if lists is None:
            lists = self._stack_lists[stack] = [list(level) for level in stack]
        self.stack_lists[k] = lists

    def store_solver(
        self,
        k: int,
        step_time_s: float,
        qp_count: int,
        status: str,
        found: bool,
        first: bool,
        retries: int = 0,
    ) -> None:
        """Row k of the solver columns (``first``: a plan was built in the step;
        ``retries``: cold retries after a failed solve); the step counts as stored from
        here on."""
        self.first_call[k] = first
        self.qp_retries[k] = retries
        self.step_time_s[k] = step_time_s
        self.qp_count[k] = qp_count
        self.status[k] = status
        self.found[k] = found
        self.k = k + 1

    def step_finite(self, k: int) -> bool:
        """True when every logged number of step k is finite (JSON would write null).

        A NaN truncated residual means "not provided" (logged as null) and is allowed.
        """
        rows = (self.q[k], self.dq[k], self.command[k], self.values[k], self.targets[k])
        rows += (self.errors[k], self.activations[k], self.error_norms[k], self.residuals[k])
        finite = bool(np.isfinite(np.concatenate(rows)).all())
        return finite and not np.isinf(self.truncated[k]).any()

    def violated_levels(self, start: int, stop: int) -> np.ndarray:
        """Levels violated at steps ``start .. stop - 1``
        (:func:`analyzer.metrics.violation.violated_levels`), for the solver messages."""
        rows = slice(start, stop)
        return violated_levels(self.levels[rows], self.activations[rows], self.residuals[rows])

    def task_messages(self, k: int) -> list[dict[str, Any]]:
        """The ``/analyzer/tasks`` entries of step k, in log order."""
        return next(self.task_message_batches(k, k + 1))

    def task_message_batches(self, start: int, stop: int) -> Iterator[list[dict[str, Any]]]:
        """:meth:`task_messages` of the steps ``start .. stop - 1``, one list per step
        (the scalar columns converted to Python numbers once for all the steps)."""
        columns = (self.levels, self.activations, self.error_norms, self.residuals)
        levels, act, norms, res = (c[start:stop].tolist() for c in columns)
        trunc = self.truncated[start:stop].tolist()
        named = list(enumerate(zip(self.names, self.dims, strict=True)))
        for j, k in enumerate(range(start, stop)):
            value, target, error = self.values[k], self.targets[k], self.errors[k]
            lv, ac, nm, rs, tr = levels[j], act[j], norms[j], res[j], trunc[j]
            yield [
                {
                    "name": name,
                    "level": lv[i],
                    "activation": ac[i],
                    "value": value[d],
                    "target": target[d],
                    "error": error[d],
                    "error_norm": nm[i],
                    "residual": rs[i],
                    "truncated_residual": tr[i],
                }
                for i, (name, d) in named
            ]

    def contact_message_batches(self, start: int, stop: int) -> Iterator[dict[str, Any]]:
        """The ``/analyzer/contacts`` message bodies (without timestamp and t) of the steps
        ``start .. stop - 1`` (nothing for a run without contacts)."""
        if not self.contact_names:
            return
        for k in range(start, stop):
            entries = []
            for i, (name, d) in enumerate(zip(self.contact_names, self.contact_dims, strict=True)):
                f = self.forces[k, d].tolist()
                entry: dict[str, Any] = {"name": name, "force": f[:3]}
                if len(f) == 6:
                    entry["torque"] = f[3:]
                entry["active"] = bool(self.contact_active[k, i])
                entry["activation"] = float(self.contact_activation[k, i])
                entry["friction_margin"] = float(self.friction_margin[k, i])
                entry["position"] = self.contact_position[k, i].tolist()
                entries.append(entry)
            yield {
                "contacts": entries,
                "dynamics_residual": float(self.dynamics_residual[k]),
                "com": self.com[k].tolist(),
            }

    def contact_series(self, k: int) -> dict[str, ContactSeries]:
        """The first ``k`` steps of every contact's columns, by name (views)."""
        out = {}
        for i, (name, d) in enumerate(zip(self.contact_names, self.contact_dims, strict=True)):
            f = self.forces[:k, d]
            out[name] = ContactSeries(
                f[:, :3],
                f[:, 3:] if f.shape[1] == 6 else None,
                self.contact_active[:k, i],
                self.contact_activation[:k, i],
                self.friction_margin[:k, i],
                self.contact_position[:k, i],
            )
        return out

    def run_data(
        self,
        path: Path,
        case: Mapping[str, Any],
        environment: Mapping[str, str],
        attachments: Sequence[str] = (),
        complete: bool = True,
    ) -> RunData:
        """The stored steps as the :class:`RunData` that reading the run's MCAP gives.

        Args:
            path: the run's MCAP file (it need not exist).
            case: the ``analyzer.case`` metadata as the reader decodes it.
            environment: the ``analyzer.environment`` metadata.
            attachments: names of the attachments (the URDF).
            complete: False for a run that was stopped before its end.
        """
        k = self.k
        return RunData(
            path=Path(path),
            t=self.t[:k],
            q=self.q[:k],
            dq=self.dq[:k],
            command=self.command[:k],
            step_time_s=self.step_time_s[:k],
            qp_count=self.qp_count[:k],
            found=self.found[:k],
            first_call=self.first_call[:k],
            qp_retries=self.qp_retries[:k],
            status=self.status[:k],
            tasks={n: _first_rows(c, k) for n, c in self.tasks.items()},
            stacks=self.stacks[:k],
            events=sorted(self.events, key=lambda e: e.t),
            case=dict(case),
            environment=dict(environment),
            control_level=self.level,
            complete=complete,
            attachments=tuple(attachments),
            joint_names=logged_joint_names(case),  # as the reader names them
            contacts=self.contact_series(k),
            dynamics_residual=self.dynamics_residual[:k] if self.contact_names else None,
            com=self.com[:k] if self.contact_names else None,
        )
