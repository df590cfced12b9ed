"""Inference with a trained classifier, and classification figures.

:class:`Classifier` loads a checkpoint (the bundled model by default) and classifies
resampled clusters in metres ((K, 128, 3), as in a segment npz's ``raw_points``) or
already-normalised ones with their extents. torch is imported when a Classifier is made.
"""

from __future__ import annotations

import os

import numpy as np

from .checkpoint import BUNDLED_MODEL
from .data import CLASSES, inputs_from_raw


class Classifier:
    """A loaded model. ``Classifier(path=None, threads=None)``; path None = the bundled model.

    Attributes: classes (tuple of names, in the model's order), n_points, path, meta.
    """

    def __init__(self, path: str | os.PathLike | None = None, threads: int | None = None,
                 fuse: bool = True):
        import torch

        from .checkpoint import load_checkpoint

        if threads:
            torch.set_num_threads(threads)
        self.path = os.fspath(path) if path is not None else str(BUNDLED_MODEL)
        model, ckpt = load_checkpoint(self.path)
        self.model = model.fuse_for_inference() if fuse else model.eval()
        self.classes = tuple(ckpt["classes"])
        self.n_points = int(ckpt["n_points"])
        self.meta = ckpt.get("meta", {})

    def predict_inputs(self, points: np.ndarray, extent: np.ndarray, batch: int = 256) -> np.ndarray:
        """Class probabilities (K, C) float32 for normalised points (K, n, 3) and extents (K, 4)."""
        import torch

        if len(points) == 0:
            return np.zeros((0, len(self.classes)), np.float32)
        out = []
        with torch.inference_mode():
            for s in range(0, len(points), batch):
                x = torch.from_numpy(np.ascontiguousarray(points[s:s + batch], dtype=np.float32))
                e = torch.from_numpy(np.ascontiguousarray(extent[s:s + batch], dtype=np.float32))
                logits, _ = self.model(x, e)
                out.append(torch.softmax(logits, 1).numpy())
        return np.concatenate(out).astype(np.float32)

    def predict_raw(self, raw_points: np.ndarray) -> np.ndarray:
        """Class probabilities (K, C) for resampled clusters in metres (K, n, 3)."""
        raw = np.asarray(raw_points, dtype=np.float32)
        if raw.ndim != 3 or raw.shape[-1] < 3:
            raise ValueError(f"expected (K, n, 3) points, got {raw.shape}")
        x, e = inputs_from_raw(raw[..., :3])
        return self.predict_inputs(x, e)

    def predict_clusters(self, points_list, seed: int = 0, n_draws: int = 1) -> np.ndarray:
        """Probabilities (K, C) for clusters of any size in metres (list of (n_i, 3)): each is
        resampled to ``n_points`` (``n_draws`` draws, probabilities averaged)."""
        from .data import make_inputs

        rng = np.random.default_rng(seed)
        acc = None
        for _ in range(max(1, n_draws)):
            x, e = make_inputs(points_list, self.n_points, rng)
            p = self.predict_inputs(x, e)
            acc = p if acc is None else acc + p
        return acc / max(1, n_draws)


def to_our_order(probs: np.ndarray, classes) -> np.ndarray:
    """Reorder the columns of probs (K, C) from ``classes`` to :data:`CLASSES`."""
    idx = [list(classes).index(c) for c in CLASSES]
    return probs[:, idx]


# --- figures ------------------------------------------------------------------------------------

def confusion_matrix(y_true: np.ndarray, y_pred: np.ndarray, n: int = len(CLASSES)) -> np.ndarray:
    """(n, n) int64 counts, rows = true class, columns = predicted class."""
    m = np.zeros((n, n), np.int64)
    np.add.at(m, (np.asarray(y_true, np.int64), np.asarray(y_pred, np.int64)), 1)
    return m


def classification_figures(y_true, y_pred, classes=CLASSES) -> dict:
    """accuracy, per_class accuracy (recall), confusion (list of rows), n, classes."""
    cm = confusion_matrix(y_true, y_pred, len(classes))
    total = cm.sum()
    per = {c: (float(cm[i, i] / cm[i].sum()) if cm[i].sum() else None) for i, c in enumerate(classes)}
    return {"n": int(total), "accuracy": float(np.trace(cm) / total) if total else None,
            "per_class": per, "confusion": cm.tolist(), "classes": list(classes)}


def format_report(fig: dict) -> str:
    """The figures as a table in the form of the DELIS thesis's Table 4.4: a confusion matrix
    (rows true class, columns predicted), each row's count and accuracy, then the overall
    accuracy."""
    classes = fig["classes"]
    cm = np.asarray(fig["confusion"])
    w = max(10, max(len(c) for c in classes) + 2)
    lines = ["Confusion matrix (rows: true class, columns: predicted class)", ""]
    lines.append(f"{'':<{w}}" + "".join(f"{c:>{w}}" for c in classes) + f"{'Total':>{w}}{'Accuracy':>{w}}")
    for i, c in enumerate(classes):
        tot = cm[i].sum()
        acc = f"{100 * cm[i, i] / tot:.1f}%" if tot else "-"
        lines.append(f"{c:<{w}}" + "".join(f"{v:>{w}d}" for v in cm[i]) + f"{tot:>{w}d}{acc:>{w}}")
    lines.append("")
    if fig["n"]:
        lines.append(f"Accuracy: {100 * fig['accuracy']:.1f}% ({int(np.trace(cm))}/{fig['n']} clusters)")
    return "\n".join(lines)
