"""Write the fingerprints of the shipped cases (tests/data/fingerprints.json).

    python scripts/fingerprint.py                 # run every case (2 processes), then write
    python scripts/fingerprint.py --runs DIR      # from DIR/<case>/run.mcap + metrics.json

Regenerate only when a change moves shipped numbers on purpose, and say why in the commit
(see analyzer/fingerprint.py).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from analyzer.case import list_cases, load_case
from analyzer.fingerprint import fingerprint
from analyzer.log import read_run

OUT = Path(__file__).resolve().parents[1] / "tests" / "data" / "fingerprints.json"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, help="folder with <case>/run.mcap and metrics.json")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    names = [load_case(p).name for p in list_cases()]
    with tempfile.TemporaryDirectory() as tmp:
        runs = args.runs
        if runs is None:
            from analyzer.reproduce import reproduce

            runs = Path(tmp)
            reproduce(runs, figures=False, progress=False, refine=False)
        prints = {}
        for name in names:
            metrics = json.loads((runs / name / "metrics.json").read_text())
            prints[name] = fingerprint(read_run(runs / name / "run.mcap"), metrics)
    args.out.write_text(json.dumps(prints, indent=1, sort_keys=True) + "\n")
    print(f"fingerprints of {len(prints)} cases -> {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
