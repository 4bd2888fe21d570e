"""Continuity of the command across task transitions: jumps and event windows.

Definitions (times in s, the command ``u`` in its logged unit: rad/s, rad/s^2 or N m):

* **Jump** at step k (k = 1..K-1): ``‖u_k − u_{k−1}‖∞``, dated ``t_k``; a jump involving
  a non-finite command (a failed step) is NaN and ignored by every maximum (failed steps
  are reported separately).
* **Schedule event**: a change of the nominal stack between consecutive entries of the
  case's ``schedule`` (``analyzer.case`` metadata; the first entry is the initial stack),
  found and classified by :func:`analyzer.schedule.derive_events`. It lasts from its ``t``
  to ``t + duration`` (an abrupt event lasts 0 s).
* **Activation event** (state-driven): for each logged task activation ``a_k``, a sample is
  *moving* when ``0 < a_k < 1`` (activation in transit) or when ``a_k ≠ a_{k−1}`` (it just
  left or reached 0 or 1, including a jump 0 -> 1 in one step), with tolerance
  :data:`~analyzer.metrics.common.ACTIVATION_TOL`. Each maximal run of consecutive moving
  samples ``k0..k1`` is one event from ``t_{k0}`` to ``t_{k1}``: it starts where the
  activation leaves 0 (or 1) and ends where it reaches 1 (or 0). Its kind is
  ``activation`` when ``a`` ended higher than it started, ``deactivation`` otherwise.
* **Event window**: from the event start to its end plus :data:`MARGIN_S`; overlapping or
  touching windows are merged (the merged kind lists the schedule kinds if any schedule
  event is part of it, else the activation kinds). A jump k is *inside* a window when its
  interval ``[t_{k−1}, t_k]`` overlaps the window.
* **Jump ratio**: max jump inside the windows / 99th percentile (linear interpolation) of
  the jumps outside them: ≈ 1 for a continuous transition, ≫ 1 for an abrupt one.
  Degenerate cases give None with a ``jump_ratio_reason``: no event; no finite jump
  inside or outside the windows; a 99th percentile of 0 outside while the inside maximum
  is > 0 (the ratio would be infinite). Both 0 gives 1.0 (nothing jumps anywhere).

Decision: the brief says "a task whose activation leaves 0 (or reaches 0) starts (ends) an
event". Read literally, a task that is normally fully active (a manipulability-driven
activation sits at 1) would be "in an event" for the whole run, and a buffer task resting
at 0.5 would never end its event. We therefore define the event as the transit of the
activation between its rest values 0 and 1, which contains the instants where it leaves 0
and reaches 0 and keeps the windows short where the activation is at rest.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from analyzer.case import ScheduleEntry
from analyzer.errors import CaseError
from analyzer.metrics.common import (
    ACTIVATION_TOL,
    TIME_TOL,
    finite,
    in_interval,
    json_float,
)
from analyzer.schedule import Event, derive_events, phased_contacts
from analyzer.stack import as_stack

MARGIN_S = 0.2  # s added after the end of every event
SCHEDULE_KEY = "analyzer.case/schedule"  # key path named in errors


@dataclass(frozen=True)
class EventWindow:
    """One (possibly merged) event and its window.

    Attributes:
        t: start of the event in s.
        end: end of the event in s (``t`` for an abrupt event).
        window_end: ``end`` + margin, in s.
        kind: schedule kind(s) (``insertion``, ``swap``, ...; ``+``-joined when merged) or
            ``activation`` / ``deactivation``.
        label: human-readable description of what happened.
        schedule: True when at least one schedule event is part of the window.
    """

    t: float
    end: float
    window_end: float
    kind: str
    label: str
    schedule: bool

    @property
    def duration(self) -> float:
        """Duration of the event itself in s (without the margin)."""
        return self.end - self.t


def schedule_entries(case: Mapping[str, Any], file: Any = None) -> list[ScheduleEntry]:
    """The schedule entries of a logged case (empty when the case has no schedule).

    Raises:
        CaseError: an entry lacks ``t`` or ``stack`` or has a non-numeric time/duration.
    """
    raw = case.get("schedule") or []
    if not isinstance(raw, list):
        raise CaseError(file, SCHEDULE_KEY, "a list of {t, duration, stack}", raw)
    entries = []
    for i, e in enumerate(raw):
        key = f"{SCHEDULE_KEY}[{i}]"
        if not isinstance(e, Mapping) or "t" not in e or "stack" not in e:
            raise CaseError(file, key, "a table with t, duration and stack", e)
        try:
            t, duration = float(e["t"]), float(e.get("duration", 0.0))
        except (TypeError, ValueError):
            raise CaseError(file, key, "numbers t and duration (s)", e) from None
        entries.append(ScheduleEntry(t, duration, as_stack(e["stack"]), str(e.get("profile", ""))))
    return entries


def schedule_events(case: Mapping[str, Any], file: Any = None) -> tuple[Event, ...]:
    """Changes of stack in a logged case's schedule (see the module definitions)."""
    contacts = phased_contacts(case.get("transition"), case.get("tasks"))
    return derive_events(schedule_entries(case, file), contacts)


def _schedule_window(ev: Event, margin: float) -> EventWindow:
    end = ev.t + ev.duration
    label = f"{ev.kind} at {ev.t:g} s over {ev.duration:g} s"
    return EventWindow(ev.t, end, end + margin, ev.kind, label, True)


def activation_windows(
    t: np.ndarray, activations: Mapping[str, np.ndarray], margin: float = MARGIN_S
) -> list[EventWindow]:
    """State-driven activation events of every task (see the module definitions).

    Args:
        t: (K,) step times in s.
        activations: task name -> (K,) activation in [0, 1] (NaN samples never move).
        margin: s added after each event.
    """
    t = np.asarray(t, dtype=float)
    out = []
    for name, a in activations.items():
        a = np.asarray(a, dtype=float)
        moving = (a > ACTIVATION_TOL) & (a < 1.0 - ACTIVATION_TOL)
        moving[1:] |= np.abs(np.diff(a)) > ACTIVATION_TOL
        edges = np.diff(np.concatenate([[0], moving.astype(int), [0]]))
        for k0, k1 in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1, strict=True):
            a0 = a[k0 - 1] if k0 > 0 else a[k0]
            kind = "activation" if a[k1] >= a0 else "deactivation"
            label = f"{kind} of {name} ({a0:.3g} -> {a[k1]:.3g})"
            out.append(EventWindow(t[k0], t[k1], t[k1] + margin, kind, label, False))
    return out


def _kinds(windows: Sequence[EventWindow]) -> str:
    pick = [w for w in windows if w.schedule] or list(windows)
    kinds: list[str] = []
    for w in pick:
        kinds += [k for k in w.kind.split("+") if k not in kinds]
    return "+".join(kinds)


def merge_windows(windows: Sequence[EventWindow]) -> list[EventWindow]:
    """Merge overlapping or touching windows, in time order."""
    groups: list[list[EventWindow]] = []
    for w in sorted(windows, key=lambda w: (w.t, w.window_end)):
        if groups and w.t <= max(g.window_end for g in groups[-1]) + TIME_TOL:
            groups[-1].append(w)
        else:
            groups.append([w])
    merged = []
    for g in groups:
        first = g[0]
        merged.append(
            replace(
                first,
                end=max(w.end for w in g),
                window_end=max(w.window_end for w in g),
                kind=_kinds(g),
                label="; ".join(w.label for w in g),
                schedule=any(w.schedule for w in g),
            )
        )
    return merged


def event_windows(run: Any, margin: float = MARGIN_S) -> list[EventWindow]:
    """Merged windows of the schedule events and of the state-driven activation events.

    Args:
        run: an :class:`analyzer.log.RunData` (``case``, ``t``, ``tasks``, ``path``).
        margin: s added after the end of every event.
    """
    sched = [_schedule_window(ev, margin) for ev in schedule_events(run.case, run.path)]
    acts = activation_windows(run.t, {n: s.activation for n, s in run.tasks.items()}, margin)
    return merge_windows(sched + acts)


def command_jumps(u: np.ndarray) -> np.ndarray:
    """(K-1,) ``‖u_k − u_{k−1}‖∞`` for k = 1..K-1 (NaN where either command is not finite)."""
    u = np.asarray(u, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    if u.shape[0] < 2:
        return np.zeros(0)
    d = np.abs(np.diff(u, axis=0))
    jumps = d.max(axis=1) if d.shape[1] else np.zeros(d.shape[0])
    jumps[~np.all(np.isfinite(d), axis=1)] = np.nan
    return jumps


def jumps_in_window(t: np.ndarray, window: EventWindow) -> np.ndarray:
    """(K-1,) mask of the jumps whose interval ``[t_{k−1}, t_k]`` overlaps the window."""
    t = np.asarray(t, dtype=float)
    return (t[1:] >= window.t - TIME_TOL) & (t[:-1] <= window.window_end + TIME_TOL)


def inside_windows(t: np.ndarray, windows: Sequence[EventWindow]) -> np.ndarray:
    """(K-1,) mask of the jumps inside any of ``windows`` (:func:`jumps_in_window`)."""
    inside = np.zeros(max(np.asarray(t).shape[0] - 1, 0), dtype=bool)
    for w in windows:
        inside |= jumps_in_window(t, w)
    return inside


def argmax_jump(t: np.ndarray, jumps: np.ndarray, mask: np.ndarray) -> tuple[Any, Any]:
    """(max jump, its time t_k) over the finite jumps of ``mask``; (None, None) if none."""
    sel = mask & np.isfinite(jumps)
    if not sel.any():
        return None, None
    idx = np.flatnonzero(sel)
    k = idx[int(np.argmax(jumps[idx]))]
    return json_float(jumps[k]), json_float(t[k + 1])


def jump_ratio(inside: np.ndarray, outside: np.ndarray, has_events: bool) -> tuple[Any, Any]:
    """(jump ratio, reason when None) from the jumps inside and outside the windows."""
    inside, outside = finite(inside), finite(outside)
    if not has_events:
        return None, "no events"
    if not inside.size:
        return None, "no steps inside the event windows"
    if not outside.size:
        return None, "no steps outside the event windows"
    top, p99 = float(inside.max()), float(np.percentile(outside, 99.0))
    if p99 == 0.0:
        return (1.0, None) if top == 0.0 else (None, "command constant outside the event windows")
    return json_float(top / p99), None


def continuity_metrics(
    t: np.ndarray,
    u: np.ndarray,
    qp_count: np.ndarray,
    windows: Sequence[EventWindow],
) -> dict[str, Any]:
    """Max jump, jump ratio and per-event jumps (see the module definitions).

    Args:
        t: (K,) step times in s.
        u: (K, nq) logged command.
        qp_count: (K,) QPs per step.
        windows: merged event windows (:func:`event_windows`).
    """
    t = np.asarray(t, dtype=float)
    qp = np.asarray(qp_count, dtype=int)
    jumps = command_jumps(u)
    everywhere = np.ones(jumps.shape, dtype=bool)
    top, top_t = argmax_jump(t, jumps, everywhere)
    inside = inside_windows(t, windows)
    events = []
    for w in windows:
        mask = jumps_in_window(t, w)
        w_max, w_t = argmax_jump(t, jumps, mask)
        steps = in_interval(t, w.t, w.window_end)
        events.append(
            {
                "t": json_float(w.t),
                "duration": json_float(w.duration),
                "window_end": json_float(w.window_end),
                "kind": w.kind,
                "label": w.label,
                "max_jump": w_max,
                "max_jump_t": w_t,
                "qp_count_min": int(qp[steps].min()) if steps.any() else None,
                "qp_count_max": int(qp[steps].max()) if steps.any() else None,
            }
        )
    ratio, reason = jump_ratio(jumps[inside], jumps[~inside], bool(windows))
    return {
        "max_command_jump": top,
        "max_command_jump_t": top_t,
        "jump_ratio": ratio,
        "jump_ratio_reason": reason,
        "events": events,
    }
