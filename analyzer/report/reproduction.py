"""``results/REPORT.md``: the reproduction report, a pure function of ``metrics.json`` files.

:func:`build_report` reads the ``metrics.json`` of the runs it names (and the
``reproduce.json`` summary beside them, when there is one) and nothing else, so a test can
check that the committed ``REPORT.md`` is exactly what those files give, and
:func:`rebuild_report` writes it again without running anything. ``analyzer reproduce``
(:mod:`analyzer.reproduce`) runs the cases and calls them. Every table goes through
:func:`analyzer.report.markdown.table`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from analyzer.claims import Verdict, failing, judge_all, kim_qp_count
from analyzer.fileio import atomic_write_text
from analyzer.report.cells import NONE, fmt, section, transition_timing_cells
from analyzer.report.contact_tables import contact_timing_section, contacts_section
from analyzer.report.contacts import contact_families
from analyzer.stack import stack_text

PAPERS = {
    "Lee 2012": "Lee, Mansard, Park 2012 — intermediate desired values (IDV), velocity level",
    "Kim 2019": "Kim et al. 2019 — continuous task transitions in HQP cascades",
}
"""Paper key (the start of a case's ``paper_source``) -> section title."""

KIM_TIMING_MS = {"with": 0.37, "without": 0.23}
"""Kim 2019 Sec. V-B: mean controller time per step during the swap scenario (0.37 ±
0.13 ms) and of the plain 3-task HQP (0.23 ± 0.14 ms); C++ qpOASES, i7 4.2 GHz."""

JUMP_RATIO_NOTE = (
    "The jump ratio (largest jump inside the event windows over the 99th percentile of "
    "the jumps outside) is kept as a secondary number: it divides by how much the "
    "command moves between events, so a smooth transition of a command that sits still "
    "between events scores ≫ 1 (and a case without events has none). The continuity "
    "order does not depend on the rest of the run: about 1 when the largest jump in "
    "the window halves with dt (continuous), about 0 when it stays (a jump)."
)

REPORT_NAME = "REPORT.md"
SUMMARY_NAME = "reproduce.json"


def _paper_of(source: str) -> str:
    return next((key for key in PAPERS if source.startswith(key)), "Other")


def load_metrics(out_root: Path, names: Sequence[str]) -> dict[str, dict[str, Any]]:
    """The ``metrics.json`` of each run name under ``out_root``."""
    return {n: json.loads((Path(out_root) / n / "metrics.json").read_text()) for n in names}


def verdicts(metrics: Mapping[str, Mapping[str, Any]]) -> dict[str, list[Verdict]]:
    """The verdict of every claim of every run (:func:`analyzer.claims.judge_all`)."""
    return judge_all({n: m.get("paper_claims", []) for n, m in metrics.items()})


def claim_failures(metrics: Mapping[str, Mapping[str, Any]], refined: bool = True) -> list[str]:
    """``case: claim (criterion)`` of every claim that fails (:func:`analyzer.claims.failing`;
    ``refined`` False: the runs at dt/2 were not made)."""
    out = []
    for name, vs in verdicts(metrics).items():
        for claim, v in zip(metrics[name].get("paper_claims", []), vs, strict=True):
            if failing(claim, v, refined):
                out.append(f"{name}: {claim['claim']} ({v.criterion}: {v.text})")
    return out


CLAIMS_HEADER = ("case", "claim", "paper", "criterion", "measured", "verdict", "figure")


def _claims_section(
    title: str, rows: Mapping[str, Mapping[str, Any]], judged: Mapping[str, Sequence[Verdict]]
) -> list[str]:
    cells: list[list[Any]] = []
    for name, m in rows.items():
        src = m["case"].get("paper_source", "")
        fig = f"[figure]({name}/command.png)"
        claims = m.get("paper_claims", [])
        if not claims:  # a case with no claim of a paper (e.g. beyond the papers' robots)
            what = f"no claim ({src})" if src else "no paper claim"
            cells.append([name, what, NONE, NONE, NONE, "**not judged**", fig])
        for c, v in zip(claims, judged[name], strict=True):
            unit = f" {c['unit']}" if c.get("unit") and c.get("measured") is not None else ""
            cells.append(
                [
                    name,
                    f"{c['claim']} ({src})",
                    c["paper"],
                    v.criterion or NONE,
                    f"{fmt(c['measured'])}{unit}",
                    f"**{v.text}**",
                    fig,
                ]
            )
    return section(title, [], CLAIMS_HEADER, cells)


REFINEMENT_HEADER = (
    "case",
    "event",
    "window [s]",
    "J(dt)",
    "J(dt/2)",
    "order",
    "jump ratio of the case",
)


def _refinement_section(metrics: Mapping[str, Mapping[str, Any]]) -> list[str]:
    intro = (
        "Each case also ran at dt/2; per event window J(h) is the largest per-step command "
        "jump ‖u_k − u_{k−1}‖∞ inside the window (from "
        f"{fmt(_lead(metrics))} s before the event to its end + margin) of the run at "
        "step h, and order = log2(J(dt) / J(dt/2)) (`analyzer/metrics/refinement.py`). "
        + JUMP_RATIO_NOTE
    )
    rows: list[list[Any]] = []
    for name, m in metrics.items():
        ref = m["continuity"].get("refinement")
        ratio = fmt(m["continuity"].get("jump_ratio"))
        if ref is None:
            rows.append([name, "not refined", "", "", "", "", ratio])
            continue
        if not ref["events"]:
            rows.append([name, "no event", "", "", "", "", ratio])
        for e in ref["events"]:
            order = fmt(e["order"]) if e["order"] is not None else f"{NONE} ({e['reason']})"
            rows.append(
                [
                    name,
                    f"{e['kind']} at {e['t']:g} s",
                    f"{e['t']:g}–{e['window_end']:g}",
                    fmt(e["jump_dt"]),
                    fmt(e["jump_dt2"]),
                    order,
                    ratio,
                ]
            )
    return section("Continuity by step refinement", [intro], REFINEMENT_HEADER, rows)


def _lead(metrics: Mapping[str, Mapping[str, Any]]) -> Any:
    refs = [m["continuity"].get("refinement") for m in metrics.values()]
    return next((r["lead_s"] for r in refs if r), None)


TIMING_HEADER = (
    "case",
    "steps in transition",
    "median in transition [ms]",
    "median without [ms]",
    "ratio",
    "paper ratio",
    "paper [ms] (different machine)",
)


def _timing_section(kim: Mapping[str, Mapping[str, Any]]) -> list[str]:
    w, wo = KIM_TIMING_MS["with"], KIM_TIMING_MS["without"]
    intro = (
        f"Kim 2019 reports a mean of {w} ms per step during its swap scenario and {wo} ms "
        f"for the plain 3-task HQP (ratio {w / wo:.2f}; C++ qpOASES on an i7 at 4.2 GHz). "
        "Ours: the median controller time of the steps inside an event (schedule "
        "transition or activation in transit, without the window margin) over the median "
        "of the other steps of the SAME run (`timing.transition`). The absolute times "
        "are from a different machine and implementation (Python loop, generated C, the "
        "machine above): only the ratio compares."
    )
    rows: list[list[Any]] = []
    for name, m in kim.items():
        rows.append([name, *transition_timing_cells(m["timing"]), f"{w / wo:.2f}", f"{w} / {wo}"])
    title = "Step time with a transition in progress (Kim 2019 Sec. V-B)"
    return section(title, [intro], TIMING_HEADER, rows)


QP_HEADER = ("case", "event", "stacks", "paper's formula", "paper", "logged QPs/step")


def _qp_section(metrics: Mapping[str, Mapping[str, Any]]) -> list[str]:
    intro = (
        "The paper's count for the event's stacks (n tasks, k the 1-based level; Ta < Tb: "
        "Ta has the higher priority) beside the largest count logged in `/analyzer/solver` "
        "while the transition is in progress (`schedule_events`, or the window of a "
        "state-driven activation). Our counts are lower for swaps of equality tasks: "
        "references stop after the swapped pair (`analyzer/controllers/hqp/transitions.py`)."
    )
    rows: list[list[Any]] = []
    for name, m in metrics.items():
        if m["case"].get("controller") != "hqp" or m["case"].get("transition") != "hqp":
            continue
        for e in m.get("schedule_events", []):
            formula, value = kim_qp_count(e["kind"], e["old"], e["new"])
            stacks = f"{stack_text(e['old'])} → {stack_text(e['new'])}"
            event = f"{e['kind']} at {e['t']:g} s"
            rows.append([name, event, stacks, formula, fmt(value), fmt(e["qp_count_max"])])
        for e in m["continuity"].get("events", []):
            kinds = set(e["kind"].split("+"))
            if kinds <= {"activation", "deactivation"}:
                formula, _ = kim_qp_count(e["kind"], [], [])
                event = f"{e['kind']} at {e['t']:.4g} s"
                rows.append([name, event, e["label"], formula, NONE, fmt(e["qp_count_max"])])
    title = "QPs per step during the transitions (Kim 2019 Sec. III)"
    return section(title, [intro], QP_HEADER, rows)


ALL_RUNS_HEADER = (
    "case",
    "controller",
    "transition",
    "level",
    "steps",
    "failed",
    "min continuity order",
    "jump ratio",
    "max jump",
    "max priority violation",
    "median step µs",
    "p99 step µs",
    "QPs/step",
)


def _min_order(m: Mapping[str, Any]) -> Any:
    ref = m["continuity"].get("refinement") or {}
    orders = [e["order"] for e in ref.get("events", []) if e.get("order") is not None]
    return min(orders) if orders else None


def _all_runs_section(metrics: Mapping[str, Mapping[str, Any]]) -> list[str]:
    rows: list[list[Any]] = []
    for name, m in metrics.items():
        c, cont, tim = m["case"], m["continuity"], m["timing"]
        pv = [
            v["max"] for v in m.get("priority_violation", {}).values() if v.get("max") is not None
        ]
        rows.append(
            [
                name,
                c["controller"],
                c["transition"],
                c["level"],
                m["steps"],
                m["failed_steps"]["count"],
                fmt(_min_order(m)),
                fmt(cont.get("jump_ratio")),
                fmt(cont.get("max_command_jump")),
                fmt(max(pv) if pv else None),
                fmt(1e6 * tim["median_s"]),
                fmt(1e6 * tim["p99_s"]),
                f"{tim['qp_count_min']}–{tim['qp_count_max']}",
            ]
        )
    return section("All runs", [], ALL_RUNS_HEADER, rows)


def build_report(out_root: Path, names: Sequence[str]) -> str:
    """The Markdown report of the runs ``names`` from their ``metrics.json`` files only
    (and ``reproduce.json``, the whole run's summary, when ``out_root`` has one)."""
    out_root = Path(out_root)
    metrics = load_metrics(out_root, names)
    judged = verdicts(metrics)
    summary_path = out_root / SUMMARY_NAME
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    lines = [
        "# Reproduction report",
        "",
        "Generated by `analyzer reproduce` (see README) from the `metrics.json` files listed",
        "at the end; `tests/test_reproduce.py` checks that this file is exactly what they give.",
        "Each claim is judged by its criterion (declared with the claim in the case file); "
        "`analyzer reproduce` exits with status 1 when one does not hold.",
        "",
    ]
    env = next(iter(metrics.values()), {}).get("environment", {})
    if env:
        lines += [
            f"Machine: {env.get('cpu', '?')}, {env.get('cores', '?')} cores; "
            f"casadi {env.get('casadi', '?')}, Python {env.get('python', '?')}.",
            "",
        ]
    if summary:
        lines += [
            f"Whole run: {summary['steps']} control steps in "
            f"{summary['wall_time_s']:.1f} s ({summary['steps_per_s']:.0f} steps/s, "
            "logs and figures included"
            + (", runs at dt/2 included" if summary.get("refined") else "")
            + ").",
            "",
        ]
    failures = claim_failures(metrics)
    total = sum(len(m.get("paper_claims", [])) for m in metrics.values())
    holding = sum(v.holds is True for vs in judged.values() for v in vs)
    lines += [f"Verdicts: {holding} of {total} claims hold."]
    lines += ["", *[f"- does not hold: {f}" for f in failures], ""] if failures else [""]
    by_paper: dict[str, dict[str, Mapping[str, Any]]] = {}
    for n, m in metrics.items():
        by_paper.setdefault(_paper_of(m.get("case", {}).get("paper_source", "")), {})[n] = m
    for paper, title in [*PAPERS.items(), ("Other", "Other cases")]:
        if by_paper.get(paper):
            lines += _claims_section(title, by_paper[paper], judged)
    lines += _refinement_section(metrics)
    if by_paper.get("Kim 2019"):
        lines += _timing_section(by_paper["Kim 2019"])
    families = contact_families(metrics)
    if families:
        lines += contacts_section(families) + contact_timing_section(families)
    lines += _qp_section(metrics)
    lines += _all_runs_section(metrics)
    lines += ["Sources:", ""] + [f"- `{n}/metrics.json`" for n in metrics] + [""]
    return "\n".join(lines)


def rebuild_report(out_root: Path) -> Path:
    """Write ``REPORT.md`` again from the ``metrics.json`` of the cases ``reproduce.json``
    names (runs nothing; e.g. after a change of the rendering), atomically.

    Returns:
        The path of ``REPORT.md``.

    Raises:
        FileNotFoundError: ``out_root`` has no ``reproduce.json`` or a named run no
            ``metrics.json``.
    """
    out_root = Path(out_root)
    names = json.loads((out_root / SUMMARY_NAME).read_text())["cases"]
    report = out_root / REPORT_NAME
    atomic_write_text(report, build_report(out_root, names))
    return report
