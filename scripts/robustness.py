"""The slow variant of ``tests/test_robustness.py``: a larger seeded grid, judged and tabled.

    python scripts/robustness.py [--seed 0] [--limits 60] [--obstacles 12] [--duration 2.0]
                                 [--out results/ROBUSTNESS.md]

Every scenario of :func:`analyzer.robustness.limit_grid` and
:func:`analyzer.robustness.obstacle_grid` runs with the HQP and the abrupt transition
(:func:`analyzer.robustness.judge`); the table gives each pair's outcome and the
properties the HQP run broke where the abrupt one is sound. Exits 1 when one is broken.
Progress goes to stderr, one line per scenario.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from analyzer.report.markdown import table
from analyzer.report.tables import format_number
from analyzer.robustness import LimitScenario, Verdict, judge, limit_grid, obstacle_grid


def _label(verdict: Verdict) -> str:
    s = verdict.scenario
    if isinstance(s, LimitScenario):
        return (
            f"{s.robot} j{s.joint} {s.side} {s.level} {s.event} kp={s.kp:g} "
            f"α={s.buffer:.3f} margin={s.margin:.2f}"
        )
    return f"obstacle {s.level} kp={s.kp:g} d_ref={s.d_ref:.3f} buffer={s.buffer:.3f}"


def _row(v: Verdict) -> list[str]:
    cells = [_label(v), "yes" if v.applies else "no"]
    for o in (v.hqp, v.abrupt):
        state = "diverged" if o.diverged else f"{o.failed_steps} failed"
        cells += [state, format_number(o.extreme), format_number(o.max_jump)]
    cells.append("; ".join(v.problems) or ("holds" if v.applies else "-"))
    return cells


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--limits", type=int, default=60, help="joint-limit scenarios")
    p.add_argument("--obstacles", type=int, default=12, help="obstacle scenarios")
    p.add_argument("--duration", type=float, default=2.0, help="s per run")
    p.add_argument("--out", type=Path, default=Path("results/ROBUSTNESS.md"))
    args = p.parse_args(argv)
    scenarios = [
        *limit_grid(args.seed, args.limits, duration=args.duration),
        *obstacle_grid(args.seed, args.obstacles, duration=max(args.duration, 3.0)),
    ]
    verdicts = []
    start = time.perf_counter()
    for i, scenario in enumerate(scenarios, 1):
        verdicts.append(judge(scenario))
        print(
            f"[{i}/{len(scenarios)}] {_label(verdicts[-1])}: "
            f"{'; '.join(verdicts[-1].problems) or 'ok'}",
            file=sys.stderr,
        )
    head = [
        "scenario",
        "claimed",
        "HQP",
        "HQP extreme",
        "HQP max jump",
        "abrupt",
        "abrupt extreme",
        "abrupt max jump",
        "verdict",
    ]
    rows = [_row(v) for v in verdicts]
    claimed = sum(v.applies for v in verdicts)
    broken = [v for v in verdicts if not v.holds]
    text = [
        "# Robustness of the HQP transitions against the abrupt ones",
        "",
        f"`python scripts/robustness.py --seed {args.seed} --limits {args.limits} "
        f"--obstacles {args.obstacles} --duration {args.duration:g}` "
        f"({time.perf_counter() - start:.0f} s). Properties and scenarios: "
        "`analyzer/robustness.py`. *extreme*: rad past the task's limit (joint scenarios) "
        "or m below d_ref (obstacle), <= 0 inside; *max jump*: largest command change in "
        "one step.",
        "",
        f"{len(verdicts)} scenarios, {claimed} claimed (the abrupt run sound), "
        f"{len(broken)} broken.",
        "",
        table(head, rows),
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(text))
    print(f"{len(verdicts)} scenarios, {claimed} claimed, {len(broken)} broken -> {args.out}")
    for v in broken:
        print(f"  {dataclasses.asdict(v.scenario)}: {'; '.join(v.problems)}")
    return 1 if broken else 0


if __name__ == "__main__":
    sys.exit(main())
