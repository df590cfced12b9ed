"""Record what the default pipeline makes of sample_data/, for tests/stages/test_outputs_kept.py.

    python scripts/build/record_outputs.py [--check]

Writes tests/data/sample_outputs.json (delis.experiments.digest). Run it only when a change is
meant to alter the outputs, and say so in the commit; --check compares instead of writing (exit 1
on a difference, listing it).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
RECORD = REPO / "tests" / "data" / "sample_outputs.json"


def main(argv=None) -> int:
    from delis.experiments.digest import differences, digest
    from delis.io.writers import atomic_write

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the recorded file, write nothing")
    a = ap.parse_args(argv)
    got = digest(REPO / "sample_data")
    if a.check:
        diffs = differences(json.loads(RECORD.read_text()), got)
        for d in diffs:
            print(d, file=sys.stderr)
        return 1 if diffs else 0
    text = json.dumps(got, indent=1) + "\n"
    atomic_write(RECORD, lambda f: f.write(text), overwrite=True, mode="w")
    print(f"{RECORD}: {len(got)} scans", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
