"""Recipes: every setting of an experiment, as frozen dataclasses (no argparse namespace).

A recipe is built once (by a script from its flags, or by a program), passed down whole, and
recorded beside what it made (report.json, a bundled file's metadata). Variants are made with
:func:`dataclasses.replace`, never by mutating one.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from . import _lib as L


@dataclass(frozen=True)
class FoldRecipe:
    """How the real data is split and which part of it a run reads.

    raw_step: every n-th scan of the raw drive (consecutive scans are near duplicates);
    min_points: objects with fewer points are "sparse" (not counted);
    folds: only these folds are held out (quick looks; () = all);
    group_folds: one model per this many groups of whole folds (0: one per fold);
    train_drives: each fold trains on this many of the other folds, drawn (0: all);
    by: "place" (drives that see one place share a fold) or "drive"."""

    raw_step: int = 5
    min_points: int = 20
    folds: tuple[str, ...] = ()
    group_folds: int = 0
    train_drives: int = 0
    by: str = "place"


@dataclass(frozen=True)
class TrainRecipe:
    """The PointNet each fold trains, and its training set.

    sources: training sources among real, crops, thesis, sim; context: with the scan context
    features; max_background / sim_background: background segments per real / simulated scan;
    hard_repeat: the real hard negatives listed this many times; sim_scenes / sim_seed: the
    simulated scenes (made when missing)."""

    width: float = 0.125
    tnet_width: float = 0.0625
    epochs: int = 12
    patience: int = 4
    seed: int = 1
    max_background: int = 100
    sim_background: int = 40
    hard_repeat: int = 1
    context: bool = True
    sources: tuple[str, ...] = ("real", "crops", "thesis", "sim")
    sim_scenes: int = 30
    sim_seed: int = 100

    def as_dict(self) -> dict:
        """The recipe as report.json records it (and as the fold caches are keyed)."""
        return {"width": self.width, "tnet_width": self.tnet_width, "epochs": self.epochs, "patience": self.patience,
                "seed": self.seed, "max_background": self.max_background, "sim_background": self.sim_background,
                "context": L.N_CONTEXT if self.context else 0, "sim_scenes": self.sim_scenes,
                **({"hard_repeat": self.hard_repeat} if self.hard_repeat != 1 else {})}


@dataclass(frozen=True)
class EvalRecipe:
    """A leave-one-place-out evaluation (:func:`delis.experiments.eval_real.run`).

    shape: also the shape model and the combination; misc_bias: the Misc priors the tables are
    printed at; ablation: the ablation's variants instead of the main run; report_locked: after
    the main run, the figures of the locked drive (:data:`delis.experiments.data.LOCKED_DRIVES`,
    which every run leaves out otherwise); tracking: also track every labelled sequence with its
    fold's models and report single-scan, online and offline naming side by side
    (:func:`delis.experiments.heldout_tracking.sequence_naming`)."""

    train: TrainRecipe = TrainRecipe()
    folds: FoldRecipe = FoldRecipe()
    shape: bool = True
    misc_bias: tuple[float, ...] = (0.0, 1.0)
    ablation: bool = False
    report_locked: bool = False
    tracking: bool = True

    def as_dict(self) -> dict:
        """report.json's "recipe" (the training recipe, and the learning curve's drawn drives)."""
        return self.train.as_dict() | ({"train_drives": self.folds.train_drives} if self.folds.train_drives else {})

    def full(self) -> dict:
        """Every field, nested (what a bundled file or a results file records)."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class BundledRecipe:
    """The bundled PointNet (delis/classify/weights/delis_pointnet.pt): the fold recipe's training set
    on every fold, longer training, the thesis clusters repeated, and the Misc prior it stores."""

    train: TrainRecipe = TrainRecipe(epochs=40, patience=8)
    raw_step: int = 5
    threads: int = 1
    thesis_repeat: int = 5
    misc_bias: float = 1.0


@dataclass(frozen=True)
class ShapeRecipe:
    """The bundled shape model (delis/classify/weights/shape_gb.npz) and how delis combines it with
    the PointNet: ``pointnet_weight`` (near, far) within and beyond ``near_range`` metres.

    The weight and ``misc_bias``, the Misc prior of the combination, are part of the recipe:
    eval_real's fixed rules on every fold gave them (report.json ``weights.all_folds`` and
    ``combined.nested.prior_all_folds``; 0.5 / 0.5, the weight rule's fallback, and 1.0 on the 22
    folds on 2026-12-23 21:36 (docs/results/weight_rule.md); the trees of 2026-12-13 were made
    with 0.6 / 0.5 and 0, those of 2026-12-24 with these). They are not read from a cache."""

    raw_step: int = 5
    min_points: int = 20
    seed: int = 1
    pointnet_weight: tuple[float, float] = (0.5, 0.5)
    near_range: float = 20.0
    misc_bias: float = 1.0


@dataclass(frozen=True)
class BoxEvalRecipe:
    """scripts/eval/eval_boxes.py: raw_step (every n-th raw scan), misc_bias (None: the bundled
    classifier's), shape (with the shape model), records (an oof_clusters.npz: also the
    out-of-fold classifiers' AP)."""

    raw_step: int = 1
    misc_bias: float | None = None
    shape: bool = True
    records: str | None = None


@dataclass(frozen=True)
class ScoreRecipe:
    """scripts/eval/fit_score.py: C (inverse L2 strength), weights ("drive": each drive weighs the
    same, "none"), misc_biases (the trade's priors, comma list), records (oof_clusters.npz
    instead of the bundled model), misc_bias (None: delis run's), shape."""

    C: float = 1.0
    weights: str = "drive"
    misc_biases: str = "0,0.5,1,1.5,2,3"
    records: str | None = None
    misc_bias: float | None = None
    shape: bool = True


@dataclass(frozen=True)
class AblationRecipe:
    """scripts/eval/ablation.py (the crop-based training data): the parts to run (``only``), the
    PointNet's width, epochs and seed, ``folds`` of KITTI frames, the thesis Misc repeat, the
    background segments per frame and the Misc priors to score at."""

    only: tuple[str, ...] = ("hgb", "tnets", "extent", "sim", "kitti")
    width: float = 0.125
    tnet_width: float = 0.0625
    epochs: int = 12
    patience: int = 6
    threads: int = 1
    seed: int = 0
    folds: int = 3
    thesis_misc_repeat: int = 1
    max_background: int = 150
    misc_bias: tuple[float, ...] = (0.0, 0.5, 1.0, 1.5, 2.0)
