"""Record the recipes in the bundled files' own metadata, without retraining them.

    python scripts/build/stamp_bundled.py [--weights delis/classify/weights] [--check]

For delis_pointnet.pt (delis.experiments.recipe.BundledRecipe) and shape_gb.npz (ShapeRecipe): checks
that every setting the file's meta records agrees with the recipe (it stops otherwise), then adds
``provenance`` (the recipe, the command, commit and date) to the meta; the weights and arrays are
unchanged, and delis_pointnet.npz is exported again from the stamped checkpoint (its recorded
sha256 follows the .pt). The inputs are recorded as unknown: the files were made before inputs
were recorded; scripts/build/train_bundled.py and train_shape.py record them when they rebuild.
--check only reports the mismatches. --combination writes ShapeRecipe's combination settings (the
PointNet's weight by range, the Misc prior) into shape_gb.npz's meta instead, the trees unchanged:
for when eval_real's rules, on more data, choose otherwise than when the trees were made.
"""

from __future__ import annotations

import argparse
import sys

from delis.experiments.bundle import set_combination, stamp_bundled
from delis.experiments.bundled import WEIGHTS
from delis.experiments.report import command_line


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", default=str(WEIGHTS), help="folder of the bundled files")
    ap.add_argument("--check", action="store_true", help="report mismatches only; write nothing")
    ap.add_argument("--combination", action="store_true",
                    help="write the shape recipe's PointNet weight and Misc prior into shape_gb.npz, trees unchanged")
    a = ap.parse_args(argv)
    if a.combination:
        meta = set_combination(a.weights, command_line("scripts/build/stamp_bundled.py", argv))
        print(f"shape_gb.npz: pointnet_weight {meta['pointnet_weight']}, misc_logit_bias {meta['misc_logit_bias']} "
              f"(was {meta['provenance']['combination_before']})", file=sys.stderr)
        return 0
    bad = stamp_bundled(a.weights, command_line("scripts/build/stamp_bundled.py", argv), a.check)
    for m in bad:
        print(m, file=sys.stderr)
    if not bad and not a.check:
        print(f"stamped the bundled files in {a.weights}", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
