"""The Python API for scripts and notebooks (re-exported from :mod:`analyzer`).

Example::

    import analyzer
    case = analyzer.load_case("planar_insertion_idv")          # a name in cases/ or a path
    run = analyzer.run(case)                                   # in memory, nothing written
    run.metrics["continuity"]["max_command_jump"]
    run.t, run.q, run.command                                  # (steps,), (steps, nq), (steps, nv)
    run.tasks["ee"].error                                      # (steps, dim)
    run.solver.qp_count, run.solver.step_time_s, run.solver.found
    df = run.to_dataframe()                                    # needs pandas
    again = analyzer.read_run("results/planar_insertion_idv/run.mcap")
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analyzer.case import Case, load_case


@dataclass(frozen=True, eq=False)
class SolverSeries:
    """Per-step solver numbers of a run.

    Attributes:
        qp_count: (K,) QPs (or pseudo-inverse cascades) solved per step.
        step_time_s: (K,) wall time of each controller step in s.
        found: (K,) False where the step failed (the fallback command was applied).
        status: the solver status text of each step.
        qp_retries: (K,) cold retries of each step after a failed (hot-started) solve.
    """

    qp_count: np.ndarray
    step_time_s: np.ndarray
    found: np.ndarray
    status: list[str]
    qp_retries: np.ndarray


@dataclass(frozen=True, eq=False)
class Run:
    """One run: its arrays (:class:`analyzer.log.RunData`), metrics and output folder.

    Attributes:
        data: the run's arrays, one row per step.
        metrics: the metrics (equal to ``metrics.json``, wall times included for a run
            made in this process; recomputed from the log by :func:`read_run`).
        out_dir: the run folder, or None for a run in memory.
    """

    data: Any
    metrics: Mapping[str, Any]
    out_dir: Path | None = None

    @property
    def name(self) -> str:
        """The case name."""
        return self.data.name

    @property
    def t(self) -> np.ndarray:
        """(K,) simulated time in s."""
        return self.data.t

    @property
    def q(self) -> np.ndarray:
        """(K, nq) joint positions (rad or m); a floating base: the base position (m) and
        quaternion xyzw first (nq = 7 + joints)."""
        return self.data.q

    @property
    def dq(self) -> np.ndarray:
        """(K, nv) joint velocities; a floating base: the base twist in the base frame
        first (nv = 6 + joints)."""
        return self.data.dq

    @property
    def joint_q(self) -> np.ndarray:
        """(K, n) positions of the actuated joints (``q`` without a floating base's pose)."""
        return self.data.joint_q

    @property
    def joint_dq(self) -> np.ndarray:
        """(K, n) rates of the actuated joints (``dq`` without a floating base's twist)."""
        return self.data.joint_dq

    @property
    def base_position(self) -> np.ndarray | None:
        """(K, 3) a floating base's position in the world (m); None on a fixed base."""
        return self.data.base_position

    @property
    def command(self) -> np.ndarray:
        """(K, nv) the applied command: dq (velocity), ddq (acceleration) or tau (N m);
        on a floating base at the torque level, (K, n): the actuated joints' tau."""
        return self.data.command

    @property
    def tasks(self) -> Mapping[str, Any]:
        """Per task name: ``value``, ``target``, ``error`` (K, d), ``activation``,
        ``level``, ``error_norm``, ``residual``, ``truncated_residual`` (K,)."""
        return self.data.tasks

    @property
    def contacts(self) -> Mapping[str, Any]:
        """Per contact task (a torque-level run with contacts; empty otherwise): ``force``
        (K, 3) in world axes (N), ``torque`` (K, 3) of a surface contact (N m) or None,
        ``active`` (K,) bool, ``activation`` (K,) in [0, 1], ``friction_margin`` (K,) N
        (:class:`analyzer.log.reader.ContactSeries`)."""
        return self.data.contacts

    @property
    def com(self) -> np.ndarray | None:
        """(K, 3) the centre of mass in the world (m) of a run with contacts (logged in
        ``/analyzer/contacts``), else None."""
        return getattr(self.data, "com", None)

    @property
    def support_margin(self) -> np.ndarray:
        """(K,) signed distance (m) of the CoM's xy to the boundary of the active
        contacts' support polygon, > 0 inside (the static criterion of
        :mod:`analyzer.metrics.support`; NaN where no contact is active); (0,) without
        contacts."""
        from analyzer.metrics.support import support_margin

        return support_margin(self.data)

    @property
    def solver(self) -> SolverSeries:
        """QP counts, step times, success flags, statuses and cold retries per step."""
        d = self.data
        retries = np.zeros(d.steps, int) if d.qp_retries is None else d.qp_retries
        return SolverSeries(d.qp_count, d.step_time_s, d.found, d.status, retries)

    @property
    def events(self) -> list[Any]:
        """The ``/analyzer/events`` entries (time, level, source, text)."""
        return self.data.events

    def to_dataframe(self) -> Any:
        """The run as a pandas DataFrame, one row per step, indexed by ``t``.

        Columns: ``q.<joint>``, ``dq.<joint>``, ``command.<joint>`` per joint, named as
        in the URDF (``q.panda_joint1``; ``q[i]`` for a log without joint names), after a
        floating base's ``q.base_x`` ... ``q.base_qw`` and ``dq.base_vx`` ... ``dq.base_wz``
        (:data:`BASE_Q`, :data:`BASE_V`), ``qp_count``,
        ``step_time_s``, ``found``, ``status``, ``qp_retries``, and per task ``<task>.value[i]``,
        ``<task>.target[i]``, ``<task>.error[i]``, ``<task>.activation``, ``<task>.level``,
        ``<task>.residual``, ``<task>.truncated_residual``, and per contact task (runs with
        contacts) ``contact.<name>.fx``, ``.fy``, ``.fz`` (N, world axes), a surface
        contact's ``.tx``, ``.ty``, ``.tz`` (N m), ``contact.<name>.activation``, its
        frame position ``contact.<name>.px``, ``.py``, ``.pz`` (m, world) and the centre
        of mass ``com.x``, ``com.y``, ``com.z`` (m, world).

        Raises:
            ImportError: pandas is not installed (``pip install "analyzer[dataframe]"``).
        """
        try:
            import pandas as pd
        except ImportError as exc:
            raise ImportError(
                'Run.to_dataframe needs pandas: pip install "analyzer[dataframe]" '
                "(or pip install pandas)"
            ) from exc
        d = self.data
        cols: dict[str, Any] = {}
        names = tuple(getattr(d, "joint_names", ()) or ())
        for key in ("q", "dq", "command"):
            arr = getattr(d, key)
            labels = _state_labels(key, names, arr.shape[1])
            cols.update({label: arr[:, i] for i, label in enumerate(labels)})
        s = self.solver
        cols.update(
            qp_count=s.qp_count,
            step_time_s=s.step_time_s,
            found=s.found,
            status=s.status,
            qp_retries=s.qp_retries,
        )
        for name, task in d.tasks.items():
            for key in ("value", "target", "error"):
                arr = getattr(task, key)
                cols.update({f"{name}.{key}[{i}]": arr[:, i] for i in range(arr.shape[1])})
            for key in ("activation", "level", "residual", "truncated_residual"):
                cols[f"{name}.{key}"] = getattr(task, key)
        for name, c in (getattr(d, "contacts", None) or {}).items():
            parts = [("f", c.force)] + ([] if c.torque is None else [("t", c.torque)])
            for prefix, arr in parts:
                cols.update({f"contact.{name}.{prefix}{a}": arr[:, i] for i, a in enumerate("xyz")})
            cols[f"contact.{name}.activation"] = c.activation
            if c.position is not None:
                cols.update({f"contact.{name}.p{a}": c.position[:, i] for i, a in enumerate("xyz")})
        com = getattr(d, "com", None)
        if com is not None:
            cols.update({f"com.{a}": com[:, i] for i, a in enumerate("xyz")})
        return pd.DataFrame(cols, index=pd.Index(d.t, name="t"))


BASE_Q = ("base_x", "base_y", "base_z", "base_qx", "base_qy", "base_qz", "base_qw")
"""Names of a floating base's 7 coordinates of q (position, quaternion xyzw)."""
BASE_V = ("base_vx", "base_vy", "base_vz", "base_wx", "base_wy", "base_wz")
"""Names of a floating base's 6 coordinates of dq (twist in the base frame)."""


def _state_labels(key: str, joints: tuple[str, ...], width: int) -> list[str]:
    """Column labels of ``key`` (q, dq, command) of ``width`` numbers: ``key.<joint>``,
    after the base's coordinates on a floating base (7 in q, 6 in dq and a velocity or
    acceleration command); ``key[i]`` when the log names no joints (or not uniquely)."""
    if joints and len(set(joints)) == len(joints):
        for base in ((), BASE_Q if key == "q" else BASE_V):
            if width == len(base) + len(joints):
                return [f"{key}.{n}" for n in (*base, *joints)]
    return [f"{key}[{i}]" for i in range(width)]


def run(
    case: Case | str | Path,
    out: str | Path | None = None,
    *,
    progress: bool = False,
    figures: bool | None = None,
    codegen: bool = True,
) -> Run:
    """Run a case and return its :class:`Run`.

    Args:
        case: a :class:`~analyzer.case.Case`, or a case name in ``cases/`` or a path.
        out: None (default): in memory, nothing written. A folder: also write
            ``out/<name>/`` (``run.mcap``, ``metrics.json``, figures) as ``analyzer run``.
        progress: show the progress bar (on a terminal only).
        figures: write the PNG figures (default: when ``out`` is given).
        codegen: use generated, compiled C for the model (default) or interpreted CasADi.

    Raises:
        CaseError: the case is invalid (nothing is written).
        RunInterrupted: SIGINT/SIGTERM stopped the run (what ran is written).
    """
    from analyzer.simulation import run_case

    if not isinstance(case, Case):
        case = load_case(case)
    result = run_case(
        case,
        None if out is None else Path(out),
        codegen=codegen,
        progress=progress,
        figures=out is not None if figures is None else figures,
    )
    return Run(result.run, dict(result.metrics or {}), result.out_dir)


def read_run(path: str | Path) -> Run:
    """A logged run read back from its ``run.mcap``, metrics recomputed from the log.

    Raises:
        AnalyzerError: not a readable MCAP file.
    """
    from analyzer.log import read_run as read_log
    from analyzer.simulation import run_metrics

    data = read_log(Path(path))
    return Run(data, run_metrics(data), Path(path).parent)


__all__ = ["Run", "SolverSeries", "load_case", "read_run", "run"]
