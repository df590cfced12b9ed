"""The records delis prints and writes for its clusters, built from plain arrays.

JSON Lines dicts of a scan's clusters (:func:`cluster_records`) and of a pre-cut cluster file's
(:func:`cluster_file_records`); the KITTI label objects of classified clusters
(:func:`kitti_objects`, camera frame). Nothing here writes a file (:mod:`delis.io.writers` does)
or imports a stage above it: :class:`delis.io.segments.Segments` builds its ``records()`` and
``to_kitti()`` from these.
"""

from __future__ import annotations

import numpy as np

from ..classes import CLASSES


def _r(v, nd=3):
    return [round(float(x), nd) for x in v]


def cluster_records(segments) -> list[dict]:
    """One JSON-ready dict per cluster: frame, cluster, n_points, centroid, box (+ class, score)."""
    out = []
    for k in range(len(segments)):
        b = segments.boxes[k]
        rec = {"frame": segments.frame, "cluster": k, "n_points": int(segments.n_points[k]),
               "centroid": _r(segments.centroids[k]),
               "box": {"center": _r(b[:3]), "size": _r(b[3:6]), "yaw": round(float(b[6]), 4)}}
        if segments.class_ids is not None:
            rec["class"] = str(segments.class_names[segments.class_ids[k]])
            rec["score"] = round(float(segments.scores[k]), 4)
        if getattr(segments, "track_ids", None) is not None:
            rec["track_id"] = int(segments.track_ids[k])
        out.append(rec)
    return out


def kitti_objects(segments, min_score: float = 0.0, misc: bool = True) -> list:
    """KITTI label objects (camera frame, score in the 16th column) for classified segments
    with a calib; boxes wholly behind the camera or outside the image are dropped, and so
    are clusters whose score is below ``min_score`` and, unless ``misc``, the Misc ones (the npz
    keeps every cluster)."""
    from .kitti import velo_boxes_to_objects

    calib = segments.calib
    if calib is None:
        return []
    keep = np.asarray(segments.scores, dtype=np.float64) >= min_score
    if not misc:
        keep &= np.asarray(segments.class_names)[np.asarray(segments.class_ids, dtype=np.int64)] != "Misc"
    keep = np.flatnonzero(keep)
    names = [str(segments.class_names[segments.class_ids[k]]) for k in keep]
    return velo_boxes_to_objects(np.asarray(segments.boxes, np.float64)[keep], calib, names,
                                 np.asarray(segments.scores, dtype=np.float64)[keep], drop_empty=True)


def cluster_file_records(clusters, probs: np.ndarray, classes, source: str) -> list[dict]:
    """JSON Lines records for a pre-cut cluster file: file, cluster, class, score, scores{},
    and ``label`` (the true class) when the file has labels."""
    recs = []
    ids = probs.argmax(1) if len(probs) else []
    for i, c in enumerate(ids):
        r = {"file": source, "cluster": i, "class": classes[c], "score": round(float(probs[i, c]), 4),
             "scores": {n: round(float(probs[i, j]), 4) for j, n in enumerate(classes)}}
        if clusters.labels[i] >= 0:
            r["label"] = CLASSES[clusters.labels[i]]
        recs.append(r)
    return recs
