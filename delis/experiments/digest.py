"""What the default pipeline makes of a folder of scans, as a small record that a test can hold
the code to: ``scripts/build/record_outputs.py`` writes it for ``sample_data/`` into
``tests/data/sample_outputs.json``, and ``tests/stages/test_outputs_kept.py`` asks today's code for
the same.

Per scan: the SHA-256 of the point labels (int32) and of the resampled points (float32: copies of
the scan's own coordinates, so exact on any machine), and the cluster sizes and classes (exact);
the centroids, fitted and completed boxes and scores, rounded, are compared within a tolerance, so
that another CPU's BLAS or C library rounding the last bits otherwise does not fail it. A change
that is meant to alter the outputs records the file again and says so in its commit.
"""

from __future__ import annotations

import hashlib

import numpy as np

from . import _lib as L

#: decimals kept of the float outputs, and the tolerance they are compared within
DECIMALS = 6
TOLERANCE = 1e-4


def _sha(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def digest(folder) -> dict:
    """{frame: record} of every scan in ``folder`` (``delis run`` with the defaults, bundled models)."""
    from delis.pipeline import classify_segments

    clf = L.Classifier(threads=1)
    out = {}
    for scan in L.open_input(str(folder)):
        segs = classify_segments(L.segment_scan(scan, L.PipelineConfig()), clf)
        r = lambda a: np.round(np.asarray(a, np.float64), DECIMALS).tolist()  # noqa: E731
        out[scan.frame] = {
            "labels_sha256": _sha(np.asarray(segs.labels, np.int32)),
            "raw_points_sha256": _sha(np.asarray(segs.raw_points, np.float32)),
            "n_points": np.asarray(segs.n_points).astype(int).tolist(),
            "classes": [str(segs.class_names[i]) for i in segs.class_ids],
            "centroids": r(segs.centroids), "fitted_boxes": r(segs.fitted_boxes), "boxes": r(segs.boxes),
            "scores": r(segs.scores),
        }
    return out


def differences(want: dict, got: dict) -> list[str]:
    """What differs between two digests (empty: the same outputs)."""
    diffs = []
    if sorted(want) != sorted(got):
        return [f"frames {sorted(want)} recorded, {sorted(got)} now"]
    for frame, w in want.items():
        g = got[frame]
        for k in ("labels_sha256", "raw_points_sha256", "n_points", "classes"):
            if w[k] != g[k]:
                diffs.append(f"{frame}: {k} differs")
        for k in ("centroids", "fitted_boxes", "boxes", "scores"):
            a, b = np.asarray(w[k], np.float64), np.asarray(g[k], np.float64)
            if a.shape != b.shape or not np.allclose(a, b, rtol=0, atol=TOLERANCE):
                worst = float(np.abs(a - b).max()) if a.shape == b.shape and a.size else float("nan")
                diffs.append(f"{frame}: {k} differs (largest difference {worst:.3g})")
    return diffs
