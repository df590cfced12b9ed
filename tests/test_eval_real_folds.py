"""scripts/eval_real.py's fold logic: which drives a held-out fold's models may train on."""

import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
eval_real = pytest.importorskip("eval_real")

FOLDS = [f"drive_{i:02d}" for i in range(11)]
REAL = [{"fold": f} for f in FOLDS for _ in range(2)]  # two scans per drive


def _args(k, seed=1):
    return SimpleNamespace(train_drives=k, seed=seed)


def test_every_other_drive_trains_by_default():
    assert eval_real.kept_out(REAL, ["drive_03"], _args(0)) == {"drive_03"}
    # asking for as many drives as there are, or more, is the same
    assert eval_real.kept_out(REAL, ["drive_03"], _args(10)) == {"drive_03"}
    assert eval_real.kept_out(REAL, ["drive_03"], _args(50)) == {"drive_03"}


@pytest.mark.parametrize("k", [1, 3, 6])
def test_train_drives_keeps_k_other_drives_and_never_the_held_out_one(k):
    for held in (["drive_00"], ["drive_05", "drive_07"]):
        out = eval_real.kept_out(REAL, held, _args(k))
        assert set(held) <= out
        train = set(FOLDS) - out
        assert len(train) == k and not train & set(held)
        # the PointNet and the shape model of a fold ask twice: they must get the same drives
        assert eval_real.kept_out(REAL, held, _args(k)) == out


def test_the_draw_differs_between_folds_and_seeds():
    draws = {frozenset(set(FOLDS) - eval_real.kept_out(REAL, [f], _args(3))) for f in FOLDS}
    assert len(draws) > 5
    by_seed = {frozenset(set(FOLDS) - eval_real.kept_out(REAL, ["drive_00"], _args(3, s))) for s in range(8)}
    assert len(by_seed) > 1


def test_draws_label_every_class_or_the_run_stops():
    import numpy as np

    def scan(fold, classes):
        return {"fold": fold, "labels_label": np.array(classes + [-1]), "crop_class": np.array([], np.int64)}

    # only drive_00 holds a cyclist (class 2): a one-drive training set must be drive_00
    real = [scan(f, [0, 3]) for f in FOLDS[1:]] + [scan("drive_00", [0, 1, 2, 3])]
    for f in FOLDS[1:]:
        assert set(FOLDS) - eval_real.kept_out(real, [f], _args(1)) == {"drive_00"}
    with pytest.raises(SystemExit, match="label every class"):
        eval_real.kept_out(real, ["drive_00"], _args(1))
