"""Write the fingerprints of the shipped cases (tests/data/fingerprints.json).

    python scripts/fingerprint.py                 # run every case in memory (2 processes)
    python scripts/fingerprint.py --runs DIR      # from DIR/<case>/run.mcap + metrics.json

Both give the same file: a run in memory and the same run logged and read back have the
same arrays and metrics (see analyzer/fingerprint.py). Regenerate only when a change moves
shipped numbers on purpose, and say why in the commit.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from analyzer.case import list_cases, load_case
from analyzer.fingerprint import case_fingerprints, fingerprint
from analyzer.log import read_run

OUT = Path(__file__).resolve().parents[1] / "tests" / "data" / "fingerprints.json"


def logged_fingerprints(runs: Path, names: list[str]) -> dict[str, dict]:
    """The fingerprints of the logged runs ``runs/<name>/`` (``run.mcap``, ``metrics.json``)."""
    prints = {}
    for name in names:
        metrics = json.loads((runs / name / "metrics.json").read_text())
        prints[name] = fingerprint(read_run(runs / name / "run.mcap"), metrics)
    return prints


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, help="folder with <case>/run.mcap and metrics.json")
    parser.add_argument("--jobs", type=int, default=2, help="processes of the runs in memory")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    cases = list_cases()
    if args.runs is None:
        prints = case_fingerprints(cases, jobs=args.jobs)
    else:
        prints = logged_fingerprints(args.runs, [load_case(p).name for p in cases])
    args.out.write_text(json.dumps(prints, indent=1, sort_keys=True) + "\n")
    print(f"fingerprints of {len(prints)} cases -> {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
