"""Write the README's headline table (between its headline markers) from the measured results.

    python scripts/eval/headline.py --measure     # measure (eval_real ~10-25 min, bench_run ~1 min), then write
    python scripts/eval/headline.py               # write from docs/results/eval_real.json and bench_run.json

The table (delis.experiments.report.headline_table): Car, Pedestrian and Cyclist found and named,
held out, false alarms per scan (camera's view, 360 degrees), what the training seed alone
moves of them (docs/results/ensemble.json, from scripts/eval/ensemble.py, shown only while its
default seed's figures are the headline's), Car BEV AP and the speed of `delis run`, each with
the command and date that measured it. It replaces what lies between
``<!-- headline:start -->`` and ``<!-- headline:end -->`` in README.md and fails if they are missing.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from delis.errors import DelisError
from delis.experiments.report import RESULTS, headline_table, update_headline

REPO = Path(__file__).resolve().parents[2]
MEASURE = (["scripts/eval/eval_real.py"], ["scripts/bench/bench_run.py"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--measure", action="store_true", help="run eval_real.py and bench_run.py first")
    ap.add_argument("--readme", default=str(REPO / "README.md"))
    ap.add_argument("--results", default=str(RESULTS), help="folder of the result files [docs/results]")
    a = ap.parse_args(argv)
    if a.measure:
        for cmd in MEASURE:
            subprocess.run([sys.executable, str(REPO / cmd[0]), *cmd[1:], "--results", a.results], check=True,
                           cwd=REPO)
    changed = update_headline(a.readme, headline_table(a.results))
    print(f"{a.readme}: headline {'written' if changed else 'unchanged'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except DelisError as e:  # missing markers or results: one line, no traceback
        sys.exit(f"headline: {e}")
