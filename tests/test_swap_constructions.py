"""scripts/swap_constructions.py: which cases it runs and what it measures per event (on a
synthetic log; the full run is results/swap_constructions/SWAP.md)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location(
    "swap_constructions", ROOT / "scripts" / "swap_constructions.py"
)
swap_constructions = importlib.util.module_from_spec(_spec)
sys.modules["swap_constructions"] = swap_constructions  # dataclasses look their module up
_spec.loader.exec_module(swap_constructions)


def test_the_shipped_swap_case_is_selected_with_its_five_reorders():
    cases = {case.name: case for case in swap_constructions.swap_cases()}
    assert "swap_three_tasks_hqp" in cases
    assert "swap_three_tasks_abrupt" not in cases  # no continuous transition to compare
    events = swap_constructions.reordering_events(cases["swap_three_tasks_hqp"])
    assert [ev.t for ev in events] == [1.0, 3.0, 6.0, 11.0, 18.0]


def _series(level, error_norm):
    return SimpleNamespace(level=np.asarray(level), error_norm=np.asarray(error_norm, float))


def test_event_rows_take_peaks_inside_the_window_and_errors_at_its_middle():
    t = np.linspace(0.0, 4.0, 401)  # 10 ms steps
    dq = np.zeros((t.size, 2))
    dq[t.searchsorted(0.5), 1] = -9.0  # before the window: ignored
    dq[t.searchsorted(1.5), 0] = -2.5
    command = np.zeros((t.size, 2))
    command[t.searchsorted(2.0), 1] = 7.0
    command[t.searchsorted(3.5), 0] = 99.0  # after the window: ignored
    found = np.ones(t.size, bool)
    found[t.searchsorted(1.2)] = False
    run = SimpleNamespace(
        t=t,
        dq=dq,
        command=command,
        found=found,
        tasks={"T2": _series(np.zeros(t.size, int), t), "T1": _series(-np.ones(t.size), t)},
    )
    event = SimpleNamespace(t=1.0, end=3.0, old=(("T1",), ("T2",)), new=(("T2",), ("T1",)))
    (row,) = swap_constructions.event_rows("case", "paper", run, [event])
    assert (row.peak_dq, row.peak_command, row.failed_steps) == (2.5, 7.0, 1)
    assert row.peak_jump == 7.0  # 0 -> 7 -> 0 inside; the 99 after the window not counted
    assert row.mid_errors == (("T2", 2.0),)  # T1 not in the stack there (level -1)
    assert row.change == "T1 < T2 → T2 < T1"
    text = swap_constructions.markdown([row], {"case": "torque"}, "cmd")
    assert "| 1–3 | T1 < T2 → T2 < T1 | paper | 2.5 | 7 | 7 | 2 | 1 |" in text
