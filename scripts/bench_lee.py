"""The Lee 2012 table of results/BENCH.md: IDV, continuous inverse and the abrupt switch.

Run alone (``--out FILE`` also writes it)::

    python scripts/bench_lee.py [--steps N] [--quick] [--out FILE]

The planar arm of Lee 2012 Sec. V-A: the link-2 task inserted below the EE task over one
window, then the plain cascade; each controller's ``step`` on the inputs of the schedule
walked open-loop (state held at q0), timed side by side (:func:`benchlib.measure`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from benchlib import (
    DT,
    HEAD,
    Call,
    Row,
    Settings,
    load,
    measure,
    stats_of,
    step_table,
    table_main,
    window_steps,
    with_ratios,
)

TITLE = "Planar arm (Lee 2012 Sec. V-A): IDV and continuous inverse"


def planar_case(controller: str, window: int) -> dict[str, Any]:
    """Lee 2012 Sec. V-A on the planar arm: link-2 task inserted below the EE task."""
    w = window * DT
    t0 = HEAD * DT
    return {
        "name": f"bench_planar_{controller}",
        "robot": "robots/planar3.urdf",
        "level": "velocity",
        "controller": controller,
        "transition": controller if controller != "null_space" else "abrupt",
        "duration": t0 + 2 * w,
        "dt": DT,
        "profile": "linear",
        "initial": {"q": [0.3, 0.6, 0.6]},
        "tasks": [
            {
                "name": "ee",
                "type": "frame_position",
                "frame": "ee",
                "axes": "xy",
                "target": {
                    "type": "ellipse",
                    "center": [0.3, 1.1],
                    "radii": [0.05, 0.05],
                    "plane": "xy",
                    "period": 2.0,
                },
                "gain": 5.0,
            },
            {
                "name": "link2",
                "type": "frame_position",
                "frame": "link2_tip",
                "axes": "xy",
                "target": [1.0, 0.2],
                "gain": 5.0,
            },
        ],
        "schedule": [
            {"t": 0.0, "stack": [["ee"]]},
            {"t": t0, "duration": w, "stack": [["ee"], ["link2"]]},
        ],
    }


PLANAR_WINDOWS = {"insertion in progress": 0, "plain cascade": 1}


def collect(settings: Settings) -> list[Row]:
    """IDV, continuous inverse and the abrupt null-space controller on the planar arm."""
    from analyzer.simulation.setup import step_input

    window = settings.window
    paths: dict[str, Call] = {}
    qps: dict[str, Callable[[int], int]] = {}
    for controller, label in (
        ("idv", "IDV (Lee 2012), numpy"),
        ("continuous_inverse", "continuous inverse (Mansard 2008), numpy"),
        ("null_space", "null-space cascade, abrupt switch (no transition), numpy"),
    ):
        setup = load(planar_case(controller, window))
        q = np.array(setup.case.initial_q)
        inputs = [step_input(setup, k * DT, q, np.zeros(3)) for k in range(setup.case.steps + 1)]
        ctrl = setup.controller
        paths[label] = (lambda c, i: lambda k: c.step(i[k]))(ctrl, inputs)
        qps[label] = (lambda c, i: lambda k: c.step(i[k]).qp_count)(ctrl, inputs)
    windows = {name: window_steps(i, window) for name, i in PLANAR_WINDOWS.items()}
    times = measure(paths, windows, rounds=settings.rounds, warmup=settings.warmup)
    rows = [
        Row(scenario, path, qps[path](windows[scenario][len(windows[scenario]) // 2]), stats_of(ns))
        for (path, scenario), ns in times.items()
    ]
    rows.sort(key=lambda r: (r.scenario != "plain cascade", r.path))
    return with_ratios(rows, "plain cascade")


def render(rows: Sequence[Row], settings: Settings) -> list[str]:
    """The section of the table."""
    return [
        f"## {TITLE}",
        "",
        "ee (2 rows) highest, link2 (2 rows) inserted below over the window; 3 joints. "
        "'QPs' = pseudo-inverse cascades solved.",
        "",
        *step_table(rows),
        "",
    ]


def main(argv: Sequence[str] | None = None) -> int:
    """Measure and print the Lee 2012 table (``--out``: write it too)."""
    return table_main(argv, script="bench_lee.py", title=TITLE, collect=collect, render=render)


if __name__ == "__main__":
    raise SystemExit(main())
