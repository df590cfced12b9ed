"""The boxes ``delis run`` gives a held-out scan's named clusters, for the detection AP.

``delis run`` boxes a cluster named Car, Pedestrian or Cyclist by the L-shape heading and the
learned box priors (:func:`delis.boxes.fit_named_boxes`, :mod:`delis.train.box_priors`). The
priors are learnt from labelled boxes, so a held-out fold's boxes take priors fitted on the other
folds' objects only (:func:`fold_priors`), from the sources the bundled table is fitted on
(``scripts/build/fit_box_priors.py``: the object and camera-view frames and the raw drive).
"""

from __future__ import annotations

import numpy as np

from . import _lib as L
from .prepare import split_points

#: The sources whose labelled boxes train the box priors (as the bundled table's).
PRIOR_SOURCES = ("object", "object_fov", "raw")
#: The classes that have box priors; a Person_sitting counts as a Pedestrian (as the bundled table's).
BOX_CLASSES = ("Car", "Pedestrian", "Cyclist")


def with_headings(objects: list[dict]) -> list[dict]:
    """``objects`` (records of :func:`delis.train.box_priors.fit_priors`), each found one (with
    ``raw_points``) given ``theta``, the L-shape heading of its cluster's points; returned."""
    found = [o for o in objects if "raw_points" in o]
    theta = L.lshape_headings(np.stack([o["raw_points"] for o in found])) if found else []
    for o, t in zip(found, theta):
        o["theta"] = float(t)
    return objects


def prior_records(d) -> list[dict]:
    """The records :func:`delis.train.box_priors.fit_priors` takes of one prepared scan's labelled
    objects of :data:`BOX_CLASSES`, with the points of the cluster that found each (as
    ``scripts/build/fit_box_priors.py`` makes them)."""
    types = ["Pedestrian" if t == "Person_sitting" else str(t) for t in d.obj_type]
    pts = split_points(d.cl_points, d.cl_offsets)
    ground = L.cluster_ground(d.context, d.boxes) if len(d.boxes) else np.zeros(0)
    out = []
    for m, t in enumerate(types):
        if t not in BOX_CLASSES:
            continue
        r = {"type": t, "drive": d.drive, "gt_box": np.asarray(d.obj_box[m], np.float64)}
        if d.obj_status[m] == "found":
            k = int(d.obj_cluster[m])
            z = pts[k][:, 2]
            r |= {"raw_points": np.asarray(d.raw_points[k], np.float64), "zlim": (float(z.min()), float(z.max())),
                  "ground": float(ground[k])}
        out.append(r)
    return with_headings(out)


def fold_priors(real) -> dict[str, dict]:
    """{fold: the box priors fitted on the labelled objects of every other fold's scans of
    :data:`PRIOR_SOURCES`}; a fold with no other fold's objects to learn from (a run over one
    fold, such as the locked drive's) gets the bundled table, which was fitted without it."""
    recs = {}
    for d in real:
        if d.source in PRIOR_SOURCES:
            recs.setdefault(d.fold, []).extend(prior_records(d))
    out = {}
    for f in sorted({d.fold for d in real}):
        other = [r for g, rs in recs.items() if g != f for r in rs]
        out[f] = L.fit_priors(other) if other else L.load_priors()
    return out


def named_boxes(d, classes, priors: dict) -> np.ndarray:
    """(K, 7) the boxes ``delis run`` gives the clusters of prepared scan ``d`` named ``classes``
    (K names) with the box priors ``priors`` (:func:`delis.pipeline.box_clusters`)."""
    ground = L.cluster_ground(d.context, d.boxes)
    return L.fit_named_boxes(np.asarray(d.raw_points, np.float32), d.boxes, list(classes),
                             L.BoxConfig(priors=priors), ground)
